"""The virtual robot: the limb built from the settings as a URDF, simulated by PyBullet.

PyBullet runs in DIRECT mode (no window), or GUI when the settings ask for it and a display
exists. The plane P is PyBullet's x–z plane (see ``server/robot_model.py``); the shoulder sits
``shoulder_height_m`` above the floor (world z). The physics time step is one control period,
so one :meth:`VirtualBackend.step` is one tick of the control loop.

Joints are driven by PyBullet's POSITION_CONTROL motors with ``maxVelocity`` set to the speed
limit, a position gain high enough that gravity sags the arm by well under a milliradian, and
the URDF's effort as the force limit.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import pybullet

from protocol.kinematics import JOINT_NAMES
from protocol.settings import Settings
from server.backends.interface import Backend, BackendError, JointReading, LinkPoints
from server.robot_model import limb_urdf
from server.scene import TIP_FRACTION, BulletScene

# PyBullet's POSITION_CONTROL: target velocity = kp·(q* − q)/dt + kd·(v* − v), then clipped
# to maxVelocity. kp = 0.5 closes most of the gap in a step: a stiff servo, like a Dynamixel's.
POSITION_GAIN = 0.5
VELOCITY_GAIN = 1.0
MAX_TORQUE_NM = 20.0  # the URDF's effort
GRAVITY_M_S2 = 9.81
HAND_LINK, TIP_LINK = 2, 3


class VirtualBackend(Backend):
    joint_names = JOINT_NAMES

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.limb = settings.limb_model()
        self.dt_s = 1.0 / settings.avatar.control_rate_hz
        self.shoulder_height_m = settings.avatar.shoulder_height_m
        mode = pybullet.DIRECT
        if settings.avatar.gui and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            mode = pybullet.GUI
        self.client = pybullet.connect(mode)
        if self.client < 0:
            raise BackendError("PyBullet: cannot connect to a physics server")
        self._closed = False
        c = self.client
        pybullet.setGravity(0, 0, -GRAVITY_M_S2, physicsClientId=c)
        pybullet.setTimeStep(self.dt_s, physicsClientId=c)
        speeds = tuple(j.max_speed_rad_s for _, j in settings.joints.items())
        self.max_speed = dict(zip(JOINT_NAMES, speeds, strict=True))
        urdf = limb_urdf(self.limb, max_speeds=(speeds[0], speeds[1], speeds[2]),
                         tip_zone=TIP_FRACTION)
        # loadURDF wants a file; it is read at once and the file is removed
        with tempfile.TemporaryDirectory(prefix="avatar-") as tmp:
            path = Path(tmp) / "fencer.urdf"
            path.write_text(urdf)
            # implicit cylinders: exact contact geometry, not the default convex meshes
            self.body = pybullet.loadURDF(
                str(path), basePosition=[0, 0, self.shoulder_height_m], useFixedBase=True,
                flags=pybullet.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=c)
        self.index = {name: i for i, name in enumerate(JOINT_NAMES)}
        home = settings.home()
        for i, q in enumerate(home):
            pybullet.resetJointState(self.body, i, q, physicsClientId=c)
        self.goals = dict(zip(JOINT_NAMES, home, strict=True))
        self.speeds = dict(self.max_speed)
        self.torque = dict.fromkeys(JOINT_NAMES, True)
        floor = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=c)
        self.floor = pybullet.createMultiBody(0, floor, physicsClientId=c)
        self.scene = BulletScene(self.client, self.body, self.shoulder_height_m, self.limb)
        # the wheeled base (server/base/virtual.py): the shoulder's offset along world x, m
        self.base_x_m = 0.0
        self.base_body: int | None = None
        self._drive()

    # -- Backend ---------------------------------------------------------------------------

    def read(self) -> dict[str, JointReading]:
        states = pybullet.getJointStates(self.body, [0, 1, 2], physicsClientId=self.client)
        return {
            name: JointReading(position_rad=float(s[0]), velocity_rad_s=float(s[1]),
                               torque_enabled=self.torque[name])
            for name, s in zip(JOINT_NAMES, states, strict=True)
        }

    def write_goals(self, goals_rad: Mapping[str, float],
                    speeds_rad_s: Mapping[str, float]) -> None:
        for name, goal in goals_rad.items():
            lo, hi = self.limb.limits[self.index[name]]
            # clamp again: this is the last line before the motor
            self.goals[name] = min(max(float(goal), lo), hi)
            speed = speeds_rad_s.get(name, self.max_speed[name])
            self.speeds[name] = min(float(speed), self.max_speed[name])
        self._drive()

    def set_torque(self, name: str, enabled: bool) -> None:
        self.torque[name] = enabled
        if enabled:
            # hold where the joint is now rather than jump back to an old goal
            self.goals[name] = float(pybullet.getJointState(
                self.body, self.index[name], physicsClientId=self.client)[0])
        self._drive()

    def step(self) -> None:
        """One physics step, then the limits held in the joints themselves.

        The motors' targets are within the limits, but a motor is a force-limited spring: a
        neighbour reversing at top speed pushes a joint held at its limit past it through the
        links' coupling (9 mrad seen at the elbow). So after each step a joint beyond a limit
        is put back on it with no velocity outward (an end stop), and a joint faster than its
        speed limit is slowed to it."""
        c = self.client
        pybullet.stepSimulation(physicsClientId=c)
        states = pybullet.getJointStates(self.body, list(self.index.values()),
                                         physicsClientId=c)
        held = False
        for (name, i), (q, v, *_) in zip(self.index.items(), states, strict=True):
            lo, hi = self.limb.limits[i]
            vmax = self.max_speed[name]
            q_held = min(max(q, lo), hi)
            v_held = min(max(v, -vmax), vmax)
            if q_held != q:
                v_held = min(v_held, 0.0) if q > hi else max(v_held, 0.0)
            if q_held != q or v_held != v:
                pybullet.resetJointState(self.body, i, q_held, v_held, physicsClientId=c)
                held = True
        if held:
            self._drive()  # the motors' commands again, as they were, after the reset

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            pybullet.disconnect(physicsClientId=self.client)

    def link_points(self) -> LinkPoints:
        hand, tip = (pybullet.getLinkState(self.body, link, computeForwardKinematics=True,
                                           physicsClientId=self.client)[4]
                     for link in (HAND_LINK, TIP_LINK))
        z0, x0 = self.shoulder_height_m, self.base_x_m
        # relative to the shoulder (protocol.messages), wherever the base has carried it
        return LinkPoints(hand_m=(float(hand[0]) - x0, float(hand[2]) - z0),
                          tip_m=(float(tip[0]) - x0, float(tip[2]) - z0),
                          source="pybullet link state")

    def scene_host(self) -> BulletScene:
        return self.scene

    def set_base_x(self, x_m: float) -> None:
        """Carry the limb on the wheeled base: its shoulder to world x = ``x_m``.

        The limb has a fixed base, so moving it is a reset of the base's pose: the joint
        states and motors are kept, and the scene's ghosts stay on the piste (world frame)."""
        from server.base.virtual import PIONEER_SIZE_M

        c = self.client
        length, width, height = PIONEER_SIZE_M
        if self.base_body is None:
            half = [length / 2, width / 2, height / 2]
            # visual only: the base is below everything the scene's contacts look at
            visual = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=half,
                                                rgbaColor=[0.8, 0.1, 0.1, 1], physicsClientId=c)
            self.base_body = pybullet.createMultiBody(0, -1, visual,
                                                      basePosition=[x_m, 0, height / 2],
                                                      physicsClientId=c)
        self.base_x_m = float(x_m)
        self.scene.x0 = self.base_x_m
        pybullet.resetBasePositionAndOrientation(self.base_body, [x_m, 0, height / 2],
                                                 [0, 0, 0, 1], physicsClientId=c)
        pybullet.resetBasePositionAndOrientation(self.body, [x_m, 0, self.shoulder_height_m],
                                                 [0, 0, 0, 1], physicsClientId=c)

    # -- internals -------------------------------------------------------------------------

    def _drive(self) -> None:
        c = self.client
        for name, i in self.index.items():
            if self.torque[name]:
                pybullet.setJointMotorControl2(
                    self.body, i, pybullet.POSITION_CONTROL, targetPosition=self.goals[name],
                    targetVelocity=0.0, positionGain=POSITION_GAIN, velocityGain=VELOCITY_GAIN,
                    force=MAX_TORQUE_NM, maxVelocity=self.speeds[name], physicsClientId=c)
            else:
                # limp: a velocity motor with no force
                pybullet.setJointMotorControl2(self.body, i, pybullet.VELOCITY_CONTROL,
                                               targetVelocity=0.0, force=0.0, physicsClientId=c)

