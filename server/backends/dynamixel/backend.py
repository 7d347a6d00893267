"""Robot mode behind the Avatar's :class:`~server.backends.interface.Backend` interface.

:class:`DynamixelBackend` puts :class:`~server.backends.dynamixel.bus.DynamixelBus` under the
control loop. One tick of the loop is one cycle on the bus: ``write_goals`` is one Sync Write
of the goals, ``read`` one group read of the telemetry (see the driver); :meth:`step` adds
nothing, so the rate the loop reaches is what the bus and the driver allow.

Faults are the driver's: a joint whose servo times out, answers corrupted packets or reports a
hardware error is reported with ``JointReading.fault`` (``"servo id 54: overload"``); while any
joint is faulted the driver holds the whole arm where it is and refuses goals. The backend
therefore sets :attr:`DynamixelBackend.fault_halts_arm`: the controller refuses every motion
with 503 naming the faulted joint, instead of accepting commands the bus would drop. The
driver probes faulted servos on every read and reopens a vanished port; when the servo answers
again the fault clears and commands are accepted again.
"""

from __future__ import annotations

from collections.abc import Mapping

from protocol.kinematics import JOINT_NAMES
from protocol.settings import Settings
from server.backends.dynamixel.bus import (
    BusFaultError,
    DynamixelBus,
    DynamixelError,
    JointState,
)
from server.backends.interface import Backend, BackendError, JointFault, JointReading

# The least goal speed written, rad/s (the driver refuses 0, which the servos read as "top
# speed").
MIN_GOAL_SPEED_RAD_S = 0.05


class DynamixelBackend(Backend):
    """The limb's servos on the bus of ``settings.bus``.

    At creation the port is opened, every configured id pinged and every servo's torque
    switched on, holding where it is (the controller starts from the joints' present
    positions).

    Args:
        settings: robot-mode settings (``bus`` and a ``servo`` for every joint).
        reconnect_interval_s: least time between two attempts to reopen a vanished port.

    Raises:
        BackendError: the settings lack the bus or a servo, the port cannot be opened, some
            servos do not answer the ping (the message lists them) or refuse torque.
    """

    joint_names = JOINT_NAMES
    fault_halts_arm = True

    def __init__(self, settings: Settings, *, reconnect_interval_s: float = 0.5) -> None:
        try:
            self.bus = DynamixelBus(settings, reconnect_interval_s=reconnect_interval_s)
        except ValueError as err:
            raise BackendError(str(err)) from None
        self.dt_s = 1.0 / settings.avatar.control_rate_hz
        self._vmax = {name: js.max_speed_rad_s for name, js in settings.joints.items()}
        self._ids = {name: js.servo.id for name, js in settings.joints.items()
                     if js.servo is not None}
        self._closed = False
        self._goals: dict[str, float] = {}  # the goals last written, rad
        try:
            self.bus.open()
        except DynamixelError as err:
            raise BackendError(str(err)) from None
        try:
            for name in self.joint_names:
                self.bus.set_torque(name, True)
        except DynamixelError as err:
            self.bus.close()
            raise BackendError(f"torque on at start: {err}") from None
        # a servo that does not answer keeps its last known position
        home = dict(zip(self.joint_names, settings.home(), strict=True))
        self._last: dict[str, tuple[float, bool]] = {n: (home[n], True)
                                                     for n in self.joint_names}
        self.read()

    # -- Backend ---------------------------------------------------------------------------

    def read(self) -> dict[str, JointReading]:
        """One telemetry cycle; never raises for bus faults (they are in ``fault``)."""
        return {name: self._reading(state) for name, state in self.bus.read_state().items()}

    def write_goals(self, goals_rad: Mapping[str, float],
                    speeds_rad_s: Mapping[str, float]) -> None:
        """One Sync Write of the goals, each with the speed of one control period's step
        (within ``speeds_rad_s``).

        The controller sends a new goal every period. Written at the top speed, each goal
        would be reached early and the servo would stop and start every period (its speed
        readout jumping between 0 and the top speed); at the speed of the step it moves
        steadily. The speed is at least the distance from the last reading to the goal over
        two periods (that reading was taken just after the previous goal was written, so a
        servo on track is two steps away): a servo that lags catches up instead of crawling.

        Nothing is written while a joint is faulted: the driver holds the arm, and the fault
        reaches the controller through :meth:`read`."""
        if not goals_rad or self.bus.faults():
            return
        speeds = {}
        for name, goal in goals_rad.items():
            vmax = min(speeds_rad_s.get(name, self._vmax[name]), self._vmax[name])
            prev = self._goals.get(name, goal)
            v = max(abs(goal - prev) / self.dt_s,
                    abs(goal - self._last[name][0]) / (2 * self.dt_s))
            speeds[name] = min(max(v, MIN_GOAL_SPEED_RAD_S), vmax)
        try:
            self.bus.write_goals(goals_rad, speeds)
            self._goals.update(goals_rad)
        except BusFaultError:
            pass  # a fault that appeared during the write: the next read reports it

    def set_torque(self, name: str, enabled: bool) -> None:
        try:
            self.bus.set_torque(name, enabled)
        except BusFaultError as err:
            reason = err.faults.get(name) or str(err)
            raise JointFault(name, self._reason(name, reason)) from None

    def step(self) -> None:
        """Nothing: the cycle's bus traffic is the goals' write and the telemetry read."""

    def close(self) -> None:
        """Halt (goal := present position, torque stays on: the arm does not drop), then
        release the port. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.bus.is_open:
                self.bus.halt()
        finally:
            self.bus.close()

    # -- internals -------------------------------------------------------------------------

    def _reason(self, name: str, fault: str) -> str:
        """``"elbow (id 54): overload"`` → ``"servo id 54: overload"`` (the API puts the
        joint's name in front)."""
        label = f"{name} (id {self._ids[name]}): "
        return f"servo id {self._ids[name]}: {fault.removeprefix(label)}"

    def _reading(self, s: JointState) -> JointReading:
        last_q, last_torque = self._last[s.name]
        q = last_q if s.position_rad is None else s.position_rad
        torque = last_torque if s.torque_enabled is None else s.torque_enabled
        self._last[s.name] = (q, torque)
        return JointReading(
            position_rad=q,
            velocity_rad_s=0.0 if s.velocity_rad_s is None else s.velocity_rad_s,
            torque_enabled=torque, load=s.load, voltage_v=s.voltage_v,
            temperature_c=s.temperature_c, error=", ".join(s.errors) or None,
            fault=None if s.fault is None else self._reason(s.name, s.fault),
            torque_lost=s.torque_lost)
