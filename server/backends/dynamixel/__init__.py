"""Robot mode: the limb's Dynamixel servos over ROBOTIS dynamixel-sdk.

``control_tables`` holds the registers and units of each model as data; ``bus`` the driver.
"""

from server.backends.dynamixel.bus import (
    BusFaultError,
    DynamixelBus,
    DynamixelError,
    JointState,
    ServosMissingError,
)

__all__ = ["BusFaultError", "DynamixelBus", "DynamixelError", "JointState", "ServosMissingError"]
