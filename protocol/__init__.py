"""The contract the brain and the Avatar share: the limb model, units, settings and messages.

No I/O happens at import; nothing here talks to a network or a device.
"""

from protocol.errors import JointLimitError, KinematicsError, SettingsError, UnreachableError
from protocol.kinematics import JOINT_NAMES, Limb, LimbPose, forward, inverse, shrink, unshrink

__all__ = [
    "JOINT_NAMES",
    "JointLimitError",
    "KinematicsError",
    "Limb",
    "LimbPose",
    "SettingsError",
    "UnreachableError",
    "forward",
    "inverse",
    "shrink",
    "unshrink",
]
