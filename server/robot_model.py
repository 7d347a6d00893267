"""A URDF of the fencer's limb built from the settings, for PyBullet.

The plane P of the paper is PyBullet's x–z plane: x1 → world x (towards the opponent), x2 →
world z (up); the joints rotate about the world y axis. URDF joint values are the paper's
angles (φ, θ, α) unchanged:

* shoulder: axis −y, so a positive φ turns the upper arm counter-clockwise in (x1, x2);
* elbow: the joint frame is turned by π about y, axis +y, so θ = 0 folds the forearm back onto
  the upper arm and θ = π stretches it (the forearm turns counter-clockwise by π − θ);
* wrist: axis +y, so a positive α flexes the foil clockwise;
* a fixed joint puts a ``tip`` link at the end of the foil.

Link indices in PyBullet: 0 upper arm, 1 forearm, 2 foil, 3 tip; the frame of link i is at the
joint that moves it (shoulder, elbow, hand, tip).
"""

from __future__ import annotations

import math

from protocol.bodies import SEGMENT_RADIUS_M
from protocol.kinematics import JOINT_NAMES, Limb

LINK_NAMES: tuple[str, str, str, str] = ("upper_arm", "forearm", "foil", "tip")

# Masses, kg: enough inertia for stable position control at 100–240 Hz.
SEGMENT_MASS_KG = {"upper_arm": 0.3, "forearm": 0.2, "foil": 0.05}


def _segment_link(name: str, length: float, rgba: str) -> str:
    r = SEGMENT_RADIUS_M[name]
    m = SEGMENT_MASS_KG[name]
    # a rod of mass m and length L about its centre: m L²/12 across, small along
    across = m * length**2 / 12 + m * r**2 / 4
    along = m * r**2 / 2
    half_pi = math.pi / 2
    geometry = f'<cylinder radius="{r:.6f}" length="{length:.6f}"/>'
    origin = f'<origin xyz="{length / 2:.9f} 0 0" rpy="0 {half_pi:.9f} 0"/>'
    return f"""
  <link name="{name}">
    <inertial>
      <origin xyz="{length / 2:.9f} 0 0"/>
      <mass value="{m}"/>
      <inertia ixx="{along:.9g}" iyy="{across:.9g}" izz="{across:.9g}" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>{origin}<geometry>{geometry}</geometry>
      <material name="{name}_colour"><color rgba="{rgba}"/></material></visual>
    <collision>{origin}<geometry>{geometry}</geometry></collision>
  </link>"""


def _revolute(name: str, parent: str, child: str, xyz: float, rpy_y: float, axis_y: int,
              limits: tuple[float, float], velocity: float) -> str:
    lo, hi = limits
    return f"""
  <joint name="{name}" type="revolute">
    <parent link="{parent}"/>
    <child link="{child}"/>
    <origin xyz="{xyz:.9f} 0 0" rpy="0 {rpy_y:.12f} 0"/>
    <axis xyz="0 {axis_y} 0"/>
    <limit lower="{lo:.12f}" upper="{hi:.12f}" effort="20" velocity="{velocity:.6f}"/>
  </joint>"""


def limb_urdf(limb: Limb, max_speeds: tuple[float, float, float] = (6.0, 6.0, 8.0),
              name: str = "fencer", tip_zone: float | None = None) -> str:
    """URDF text of the limb: base, three revolute joints, the foil and its tip.

    Args:
        limb: geometry (m) and joint limits (rad).
        max_speeds: joint speed limits (rad/s), in the order of :data:`JOINT_NAMES`.
        tip_zone: if given, the fraction of the foil at its end that the ``tip`` link covers
            with a collision cylinder (the foil's radius), so that contact queries on the tip
            link tell a touch with the point from one with the side of the foil.
    """
    lengths = {"upper_arm": limb.upper_arm, "forearm": limb.forearm, "foil": limb.foil}
    colours = {"upper_arm": "0.2 0.3 0.8 1", "forearm": "0.2 0.3 0.8 1",
               "foil": "0.1 0.8 0.9 1"}
    links = "".join(_segment_link(n, lengths[n], colours[n]) for n in LINK_NAMES[:3])
    tip = ""
    if tip_zone is not None:
        if not 0 < tip_zone <= 1:
            raise ValueError(f"tip_zone: {tip_zone} must be a fraction in (0, 1]")
        zone = tip_zone * limb.foil
        r = SEGMENT_RADIUS_M["foil"]
        tip = (f'\n    <collision><origin xyz="{-zone / 2:.9f} 0 0" rpy="0 {math.pi / 2:.9f} 0"/>'
               f'<geometry><cylinder radius="{r:.6f}" length="{zone:.9f}"/></geometry>'
               '</collision>')
    joints = (
        _revolute(JOINT_NAMES[0], "base", "upper_arm", 0.0, 0.0, -1, limb.limits[0],
                  max_speeds[0])
        + _revolute(JOINT_NAMES[1], "upper_arm", "forearm", limb.upper_arm, math.pi, 1,
                    limb.limits[1], max_speeds[1])
        + _revolute(JOINT_NAMES[2], "forearm", "foil", limb.forearm, 0.0, 1, limb.limits[2],
                    max_speeds[2])
    )
    return f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="base">
    <inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><geometry><sphere radius="0.04"/></geometry>
      <material name="base_colour"><color rgba="0.3 0.3 0.3 1"/></material></visual>
  </link>{links}
  <link name="tip">
    <inertial><mass value="0.001"/>
      <inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>{tip}
  </link>{joints}
  <joint name="tip_joint" type="fixed">
    <parent link="foil"/>
    <child link="tip"/>
    <origin xyz="{limb.foil:.9f} 0 0"/>
  </joint>
</robot>
"""
