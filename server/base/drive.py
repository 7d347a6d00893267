"""The interface between the control loop and a wheeled base, real or simulated.

Like a :class:`server.backends.interface.Backend`, a drive is created, used and closed by the
control-loop thread only. Positions are along the piste (world x, the plane's x1), m, from
where the base was when the drive opened; velocities m/s. The drive ramps its velocity at the
acceleration it was given (a Pioneer does it in its firmware); the limits of the piste are
the server's business (:mod:`server.base.control`). Which drive the settings ask for is
:func:`server.base.factory.create_drive`'s business (so that this interface imports no drive).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass


@dataclass(frozen=True)
class BaseReading:
    """The base as read at one instant; ``fault`` set when it cannot be commanded."""

    position_m: float
    heading_rad: float
    velocity_m_s: float
    fault: str | None = None


class BaseDrive(ABC):
    #: "virtual" or "pioneer"
    mode: str
    #: how old a reading may be, s (the SIP period for a Pioneer): the server brakes earlier
    latency_s: float = 0.0

    @abstractmethod
    def read(self) -> BaseReading: ...

    @abstractmethod
    def set_velocity(self, velocity_m_s: float) -> None:
        """Ramp to this velocity along x1 and keep it."""

    @abstractmethod
    def move(self, distance_m: float) -> None:
        """Travel this far along x1 from where the base is, then stop."""

    @abstractmethod
    def stop(self) -> None:
        """Decelerate to rest now."""

    @abstractmethod
    def step(self, dt_s: float) -> None:
        """One control tick: integrate (virtual) or read the serial port (Pioneer)."""

    @abstractmethod
    def close(self) -> None:
        """Stop and release. Idempotent."""
