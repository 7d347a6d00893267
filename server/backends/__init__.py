"""Backends of the Avatar, behind one interface (``base.Backend``): ``virtual`` (PyBullet) and
``dynamixel`` (real servos)."""

from __future__ import annotations

import importlib

from protocol.settings import Settings
from server.backends.interface import Backend, BackendError, JointFault, JointReading, LinkPoints

__all__ = ["Backend", "BackendError", "JointFault", "JointReading", "LinkPoints",
           "check_backend", "create_backend"]

DYNAMIXEL_MODULE = "server.backends.dynamixel"


def check_backend(settings: Settings) -> None:
    """Raise :class:`BackendError` now if the settings' mode has no backend in this build (so
    that the command line can say so before it starts serving)."""
    if settings.avatar.mode == "robot":
        try:
            module = importlib.import_module(DYNAMIXEL_MODULE)
        except ImportError as err:
            raise BackendError(f"avatar.mode = 'robot': the Dynamixel backend is not "
                               f"available ({err})") from None
        if not hasattr(module, "DynamixelBackend"):
            raise BackendError(f"avatar.mode = 'robot': the Dynamixel backend is not available "
                               f"({DYNAMIXEL_MODULE} has its bus driver but no "
                               "DynamixelBackend behind the API yet)")


def create_backend(settings: Settings) -> Backend:
    """The backend the settings' ``avatar.mode`` asks for.

    Robot mode imports ``server.backends.dynamixel`` (its own module, built separately); it
    must provide ``DynamixelBackend(settings)``.
    """
    if settings.avatar.mode == "virtual":
        from server.backends.virtual import VirtualBackend

        return VirtualBackend(settings)
    check_backend(settings)
    module = importlib.import_module(DYNAMIXEL_MODULE)
    backend: Backend = module.DynamixelBackend(settings)
    return backend
