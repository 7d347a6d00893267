"""Robot mode: the limb's Dynamixel servos over ROBOTIS dynamixel-sdk.

``control_tables`` holds the registers and units of each model as data; ``bus`` the driver;
``backend`` puts the driver behind the Avatar's ``Backend`` interface.
"""

from server.backends.dynamixel.backend import DynamixelBackend
from server.backends.dynamixel.bus import (
    BusFaultError,
    DynamixelBus,
    DynamixelError,
    JointState,
    ServosMissingError,
)

__all__ = ["BusFaultError", "DynamixelBackend", "DynamixelBus", "DynamixelError", "JointState",
           "ServosMissingError"]
