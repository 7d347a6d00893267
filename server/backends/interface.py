"""The one interface between the Avatar's control loop and a robot, real or simulated.

Every route of the API goes through the controller (``server/controller.py``), and the
controller drives one :class:`Backend`. Two implement it: ``virtual`` (PyBullet) and
``dynamixel`` (servos on a serial bus). The interface is deliberately small: read the joints,
write position goals with a speed limit, switch torque, advance one control period, close.

Threading: a backend is created, used and closed by the control-loop thread only. Nothing here
needs to be thread-safe.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from server.scene import SceneHost


class BackendError(RuntimeError):
    """The backend cannot do what it was asked (the bus is gone, the simulator died)."""


class JointFault(BackendError):
    """A joint that refuses commands: a servo in an error state, a lost servo.

    The API answers 503 with the joint and the reason; the controller aborts what moved it.
    """

    def __init__(self, joint: str, reason: str) -> None:
        self.joint = joint
        self.reason = reason
        super().__init__(f"{joint}: {reason}")


@dataclass(frozen=True)
class JointReading:
    """One joint as read at one instant. Angles are the paper's (φ, θ, α), rad.

    The servo-only fields are None where the backend has no such sensor (the simulator).
    ``fault`` is set when the joint cannot be commanded, with the reason. ``torque_lost``: the
    fault is a servo whose torque (or another register the driver wrote) reads back changed — a
    power cycle, an alarm shutdown; it stays until an explicit torque on re-arms the joint, from
    where it is.
    """

    position_rad: float
    velocity_rad_s: float
    torque_enabled: bool = True
    load: float | None = None
    voltage_v: float | None = None
    temperature_c: float | None = None
    error: str | None = None
    fault: str | None = None
    torque_lost: bool = False


@dataclass(frozen=True)
class LinkPoints:
    """Hand and foil tip in the plane P, m, as the backend measures them."""

    hand_m: tuple[float, float]
    tip_m: tuple[float, float]
    source: str


class Backend(ABC):
    """A robot the control loop can drive; see the module docstring."""

    #: joint names, in the order (shoulder, elbow, wrist)
    joint_names: tuple[str, ...]
    #: True where a fault of one joint halts the whole arm (the Dynamixel driver holds every
    #: servo and refuses goals): the controller then refuses every motion while a joint is
    #: faulted, not only the faulted joint's
    fault_halts_arm: bool = False

    @abstractmethod
    def read(self) -> dict[str, JointReading]:
        """The state of every joint, keyed by name."""

    @abstractmethod
    def write_goals(self, goals_rad: Mapping[str, float],
                    speeds_rad_s: Mapping[str, float]) -> None:
        """Command position goals (rad), each reached at no more than its speed (rad/s).

        Only the joints named are commanded. The controller has already clamped the goals to
        the joint limits; a backend may clamp again (a servo's own angle limits).
        """

    @abstractmethod
    def set_torque(self, name: str, enabled: bool) -> None:
        """Switch one joint's torque; with torque off the joint is limp."""

    @abstractmethod
    def step(self) -> None:
        """Advance one control period: step the simulation, or flush and sync the bus."""

    @abstractmethod
    def close(self) -> None:
        """Release the simulator or the port. Idempotent."""

    def link_points(self) -> LinkPoints | None:
        """The hand and tip as measured (the simulator's link state), or None to let the
        controller compute them by forward kinematics of the joint readings."""
        return None

    def scene_host(self) -> SceneHost | None:
        """The virtual scene (opponent, contacts, camera), or None where there is none."""
        return None
