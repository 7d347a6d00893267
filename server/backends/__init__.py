"""Backends behind the Avatar's API: ``virtual`` (PyBullet) and ``dynamixel`` (servos)."""

from __future__ import annotations

import importlib

from protocol.settings import Settings
from server.backends.base import Backend, BackendError, JointFault, JointReading, LinkPoints

__all__ = ["Backend", "BackendError", "JointFault", "JointReading", "LinkPoints",
           "create_backend"]


def create_backend(settings: Settings) -> Backend:
    """The backend the settings' ``avatar.mode`` asks for.

    Robot mode imports ``server.backends.dynamixel`` (its own module, built separately); it
    must provide ``DynamixelBackend(settings)``.
    """
    if settings.avatar.mode == "virtual":
        from server.backends.virtual import VirtualBackend

        return VirtualBackend(settings)
    try:
        module = importlib.import_module("server.backends.dynamixel")
    except ImportError as err:
        raise BackendError(f"avatar.mode = 'robot': the Dynamixel backend is not available "
                           f"({err})") from None
    backend: Backend = module.DynamixelBackend(settings)
    return backend
