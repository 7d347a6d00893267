"""Which wheeled-base drive the settings ask for. Apart from :mod:`server.base.drive` (the
interface), so that the interface imports none of the drives that implement it."""

from __future__ import annotations

from protocol.settings import BaseSettings, Settings
from server.backends.interface import Backend
from server.base.drive import BaseDrive


def create_drive(settings: Settings, backend: Backend) -> BaseDrive | None:
    """The drive ``settings.base`` asks for, or None where there is no ``[base]``."""
    base: BaseSettings | None = settings.base
    if base is None:
        return None
    if base.mode == "virtual":
        from server.base.virtual import VirtualBase

        return VirtualBase(base, backend)
    from server.base.pioneer import PioneerDrive

    return PioneerDrive(base)
