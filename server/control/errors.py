"""What the controller refuses, in its own words: domain exceptions, no HTTP.

Each names the ``field`` a client would fix (a joint, ``stop``, ``trajectory`` …) and the
``reason``. How each is answered (the HTTP status, and the hint naming the route that clears
it) is decided in one place, :mod:`server.errors`; the controller never says "409" or
"DELETE /v1/stop".
"""

from __future__ import annotations

# At most this many pixels a camera frame (1280 × 720), and one frame at a time, the next no
# sooner than this many seconds after the last ended (≤ 5 frames/s); see server.control.render.
RENDER_MAX_PIXELS = 1280 * 720
RENDER_MIN_INTERVAL_S = 0.2


class ControlError(Exception):
    """A command the robot's present state refuses."""

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class LoopStopped(ControlError):
    """The control loop has stopped (the backend failed): nothing can be commanded."""

    def __init__(self, reason: str) -> None:
        super().__init__("backend", reason)


class EmergencyStopEngaged(ControlError):
    def __init__(self) -> None:
        super().__init__("stop", "the emergency stop is engaged")


class TrajectoryRunning(ControlError):
    """A trajectory (or stream, or pose) owns the arm."""

    def __init__(self, traj_id: str) -> None:
        self.traj_id = traj_id
        super().__init__("trajectory", f"trajectory {traj_id} is running")


class TorqueOff(ControlError):
    def __init__(self, joint: str) -> None:
        self.joint = joint
        super().__init__(joint, "torque is off")


class UnknownTrajectory(ControlError):
    def __init__(self, traj_id: str) -> None:
        super().__init__("id", f"no trajectory {traj_id!r}")


class TrajectoryOver(ControlError):
    """An abort of a trajectory that has already ended."""

    def __init__(self, traj_id: str, state: str) -> None:
        super().__init__("id", f"trajectory {traj_id} is already {state}")


class NoScene(ControlError):
    """This mode has no virtual scene (robot mode)."""

    def __init__(self, mode: str) -> None:
        super().__init__("scene", f"there is no virtual scene in {mode} mode")


class SceneNotLoaded(ControlError):
    def __init__(self, field: str) -> None:
        super().__init__(field, "no scene is loaded")


class SceneInUse(ControlError):
    """The scene cannot be replaced while a trajectory runs on its clock."""

    def __init__(self, traj_id: str) -> None:
        super().__init__("scene", f"trajectory {traj_id} runs on the scene's clock")


class SceneIsTheOpponent(ControlError):
    """A tracker's pose while a simulated scene plays the opponent."""

    def __init__(self) -> None:
        super().__init__("scene", "a simulated scene is loaded and plays the opponent")


class ObservationOutOfOrder(ControlError):
    """A tracker's pose no later than the one before."""

    def __init__(self, t_s: float, previous_s: float) -> None:
        super().__init__("t_s", f"{t_s} s must be later than the previous observation's "
                         f"{previous_s} s")


class NotAPuppet(ControlError):
    """A person's pose of the blade while the scene is not a puppet scene."""

    def __init__(self, loaded: bool) -> None:
        super().__init__("scene", "the scene's blade follows its script, not a person"
                         if loaded else "no scene is loaded")


class PuppetPoseRefused(ControlError):
    """A person's pose of the blade that the puppet cannot take (out of reach, not rigid)."""


class NoBase(ControlError):
    def __init__(self) -> None:
        super().__init__("base", "these settings have no wheeled base")


class BaseFault(ControlError):
    def __init__(self, reason: str) -> None:
        super().__init__("base", f"{reason} (the base is halted until it recovers)")


class StreamOver(ControlError):
    """A point sent to a stream that has ended or was aborted."""

    def __init__(self, reason: str) -> None:
        super().__init__("stream", reason)


class RenderRefused(ControlError):
    """A frame asked for while one is drawn, or sooner than RENDER_MIN_INTERVAL_S after."""

    def __init__(self, retry_s: float) -> None:
        self.retry_s = retry_s
        super().__init__("render", f"one frame at a time, {RENDER_MIN_INTERVAL_S:g} s apart "
                         f"(retry in {retry_s:.2f} s)")


class RenderTooLarge(ControlError):
    def __init__(self, width: int, height: int) -> None:
        super().__init__("width", f"{width} × {height} = {width * height} pixels is more "
                         f"than {RENDER_MAX_PIXELS} (1280 × 720)")
