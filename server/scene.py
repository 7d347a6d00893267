"""The virtual scene: the opponent's bodies in PyBullet, their contacts with the limb, the camera.

Filled in by the scene work (a scenario's body, blade and obstacles as PyBullet bodies).
"""

from __future__ import annotations

import numpy as np
import pybullet

from protocol.kinematics import Limb

# The camera looks at the plane P from the side (−y), centred ahead of the shoulder.
CAMERA_DISTANCE_M = 1.6
CAMERA_TARGET_X_M = 0.35


class BulletScene:
    """What the virtual backend offers beyond the Backend interface (the ``SceneHost``)."""

    def __init__(self, client: int, robot: int, shoulder_height_m: float, limb: Limb) -> None:
        self.client = client
        self.robot = robot
        self.z0 = shoulder_height_m
        self.limb = limb

    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB image ``(height, width, 3)`` uint8 of the scene, seen from the side."""
        c = self.client
        view = pybullet.computeViewMatrix(
            cameraEyePosition=[CAMERA_TARGET_X_M, -CAMERA_DISTANCE_M, self.z0],
            cameraTargetPosition=[CAMERA_TARGET_X_M, 0.0, self.z0],
            cameraUpVector=[0, 0, 1], physicsClientId=c)
        proj = pybullet.computeProjectionMatrixFOV(
            fov=50.0, aspect=width / height, nearVal=0.05, farVal=10.0, physicsClientId=c)
        _, _, rgba, _, _ = pybullet.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER, physicsClientId=c)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()


SceneHost = BulletScene
