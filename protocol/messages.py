"""Messages on the Avatar's wire: the REST bodies and the WebSocket frames (SPEC section 10).

This module is the contract between the Avatar (``server/``) and its clients (the brain): both
import it, neither imports the other. Units are SI and every field states its unit in its name
(``_m``, ``_rad``, ``_s``, ``_rad_s``, ``_hz``) or its description. Points of the plane P are
``(x1, x2)`` in metres relative to the shoulder: x1 towards the opponent, x2 up.

Input models refuse NaN and infinity and unknown keys, so that a typo is a 422 naming the field
rather than a silently ignored option. Their numbers and flags are strict: a JSON number for a
number (``true`` is not 1.0, ``"2.5"`` is not 2.5), a JSON boolean for a flag (``1`` and
``"yes"`` are not true) — a command that moves hardware must mean what it says. Times and
durations are bounded by :data:`MAX_MOTION_S`, so that no motion ends beyond any horizon the
hardware has.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

API_PREFIX = "/v1"
# The longest motion a command may describe, s: a trajectory's last point, a duration, the
# time a low-level rotation takes at the speed asked for. Ten minutes: far beyond a bout (a
# scene's horizon is seconds) and a 10,000-point trajectory at 100 Hz (100 s), short enough
# that a typo or an attack (t_s = 1e308) cannot hold the arm for ever.
MAX_MOTION_S = 600.0

# strict: an int is a number, a bool or a string is not (pydantic's lax mode takes both)
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]
# a time or a duration of a motion, s
TimeS = Annotated[float, Field(strict=True, ge=0, le=MAX_MOTION_S, allow_inf_nan=False)]
DurationS = Annotated[float, Field(strict=True, gt=0, le=MAX_MOTION_S, allow_inf_nan=False)]
Flag = Annotated[bool, Field(strict=True)]
PointM = tuple[Finite, Finite]

# The most points one trajectory request may hold: 100 s at 100 Hz. Longer motions stream
# over /v1/ws/trajectory.
MAX_TRAJECTORY_POINTS = 10_000

TrajectoryState = Literal["running", "done", "aborted", "failed"]
ContactKind = Literal["attack", "defence", "hit", "block"]


class _Input(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Output(BaseModel):
    model_config = ConfigDict(frozen=True)


# ------------------------------------------------------------------------------------- errors


class ErrorItem(_Output):
    field: str = Field(description="the offending input, e.g. 'points[3].t_s' or 'shoulder'")
    reason: str


class ErrorBody(_Output):
    """The body of every 4xx/5xx answer: one line for people, the items for programs."""

    message: str = Field(description="'field: reason' of the first item, for people")
    detail: list[ErrorItem]


# ------------------------------------------------------------------------------- robot, joints


class Health(_Output):
    status: Literal["ok", "stopped", "degraded", "fault"] = Field(
        description="ok; stopped while the emergency stop is engaged; degraded when the control "
        "loop runs late (the p99 of its tick periods over the last 1000 ticks exceeds 5 control "
        "periods); fault when a joint or the wheeled base reports one, or the control loop has "
        "stopped")
    faults: dict[str, str] = Field(
        default_factory=dict, description="what is faulted and why: a joint's name, or "
        "\"base\" (a silent Pioneer, its port gone), or \"control\" (the control loop has stopped: "
        "a failed backend, a control process that died), with the reason; empty when none is")
    mode: Literal["virtual", "robot"]
    uptime_s: float
    control_time_s: float = Field(description="time of the control loop's clock, s")
    control_steps: int
    estopped: bool
    control_period_target_s: float = Field(description="1 / control_rate_hz, s")
    control_period_p50_s: float = Field(description="median wall-clock tick period over the "
                                        "last ticks, s")
    control_period_p99_s: float
    control_period_max_s: float
    control_period_ticks: int = Field(description="how many ticks these figures cover")


class JointInfo(_Output):
    name: str
    index: int
    lower_rad: float
    upper_rad: float
    max_speed_rad_s: float
    home_rad: float


class LimbInfo(_Output):
    upper_arm_m: float
    forearm_m: float
    foil_m: float
    reach_min_m: float
    reach_max_m: float


class RobotInfo(_Output):
    mode: Literal["virtual", "robot"]
    limb: LimbInfo
    joints: list[JointInfo]
    control_rate_hz: float
    telemetry_rate_hz: float
    realtime: bool
    watchdog_timeout_s: float
    shoulder_height_m: float
    max_trajectory_points: int = MAX_TRAJECTORY_POINTS


class JointState(_Output):
    """One joint as last read by the control loop. Servo-only fields are None in virtual mode."""

    name: str
    position_rad: float
    velocity_rad_s: float
    goal_rad: float = Field(description="the position the control loop commands now, rad")
    torque_enabled: bool
    moving: bool = Field(description="a low-level rotation or a trajectory drives this joint")
    load: float | None = Field(
        default=None, description="servo load, fraction of the maximum torque")
    voltage_v: float | None = None
    temperature_c: float | None = None
    error: str | None = Field(default=None, description="the servo's error bits, decoded")
    fault: str | None = Field(
        default=None, description="why the joint refuses commands, if it does")


class JointCommand(_Input):
    """Low level: rotate one joint to ``position_rad``, either within ``duration_s`` or at
    ``speed_rad_s``; with neither, at the joint's maximum speed."""

    position_rad: Finite
    duration_s: DurationS | None = None
    speed_rad_s: Positive | None = None

    @model_validator(mode="after")
    def _one_timing(self) -> JointCommand:
        if self.duration_s is not None and self.speed_rad_s is not None:
            raise ValueError("give duration_s or speed_rad_s, not both")
        return self


class TorqueCommand(_Input):
    enabled: Flag


class MotionAccepted(_Output):
    """Answer to a low-level rotation: where the joint goes and when it will be there."""

    name: str
    start_rad: float
    target_rad: float
    duration_s: float
    speed_rad_s: float


# ----------------------------------------------------------------------------------- the arm


class IKRequest(_Input):
    hand_m: PointM = Field(description="hand position xh = (x1, x2), m")
    alpha_rad: Finite = Field(description="wrist angle α, rad, clockwise positive")


class FKRequest(_Input):
    joints_rad: dict[str, Finite] = Field(description="shoulder φ, elbow θ, wrist α, rad")


class LimbPoints(_Output):
    """The limb in the plane P (eq 3's shrinkage is (hand_m, alpha_rad))."""

    joints_rad: dict[str, float]
    elbow_m: tuple[float, float]
    hand_m: tuple[float, float]
    tip_m: tuple[float, float]
    alpha_rad: float
    within_limits: bool


class ArmState(_Output):
    t_s: float = Field(description="control clock, s")
    joints_rad: dict[str, float]
    hand_m: tuple[float, float]
    tip_m: tuple[float, float]
    alpha_rad: float
    source: str = Field(description="where hand_m and tip_m come from (the simulator's link "
                        "state in virtual mode, forward kinematics on a robot)")


class PoseCommand(_Input):
    """High level: move hand and wrist to (hand_m, alpha_rad), in ``duration_s`` (default: as
    fast as the joints' speed limits allow)."""

    hand_m: PointM
    alpha_rad: Finite
    duration_s: DurationS | None = None
    start_with_scene: Flag = False


class TrajectoryPoint(_Input):
    """One point of a trajectory: a hand-space point (``hand_m`` and ``alpha_rad``) or a
    joint-space one (``joints_rad``, every joint by name)."""

    t_s: TimeS = Field(description="time from the trajectory's start, s (at most "
                       "MAX_MOTION_S)")
    hand_m: PointM | None = Field(default=None, description="hand position xh = (x1, x2), m")
    alpha_rad: Finite | None = Field(default=None, description="wrist angle α, rad")
    joints_rad: dict[str, Finite] | None = Field(
        default=None, description="joint angles by name, rad")

    @model_validator(mode="after")
    def _one_space(self) -> TrajectoryPoint:
        hand = self.hand_m is not None or self.alpha_rad is not None
        if hand and self.joints_rad is not None:
            raise ValueError("give hand_m with alpha_rad, or joints_rad, not both")
        if not hand and self.joints_rad is None:
            raise ValueError("give hand_m with alpha_rad, or joints_rad")
        if hand and (self.hand_m is None or self.alpha_rad is None):
            raise ValueError("hand_m and alpha_rad go together")
        return self


class TrajectoryCreate(_Input):
    """A hand-space trajectory (t, xh, α), solved by eq 16 in the server, or a joint-space one.

    The arm starts where it is at t = 0 and moves through the points, linearly interpolated in
    joint space at the control rate; it holds the last point at the end. A first point at
    ``t_s = 0`` must be where the arm already is (within 0.02 rad); every segment, the one from
    the current position to the first point included, must respect the joints' speed limits.
    """

    space: Literal["hand", "joint"]
    points: Annotated[list[TrajectoryPoint],
                      Field(min_length=1, max_length=MAX_TRAJECTORY_POINTS)]
    start_with_scene: Flag = Field(
        default=False, description="start the scene's clock at this trajectory's t = 0 (the "
        "shared scene clock); needs a scene (PUT /v1/scene)")


class TrajectoryStatus(_Output):
    id: str
    kind: Literal["trajectory", "pose", "stream"]
    space: Literal["hand", "joint"]
    state: TrajectoryState
    n_points: int
    duration_s: float = Field(description="time of the last point, s")
    elapsed_s: float = Field(description="control-clock time since t = 0, s")
    progress: float = Field(description="elapsed / duration, 0..1")
    tracking_error_m: float = Field(description="now: hand measured vs reference, m")
    max_tracking_error_m: float
    rms_tracking_error_m: float
    max_joint_error_rad: float = Field(description="largest |measured − reference| joint, rad")
    final_error_rad: float | None = Field(
        default=None, description="at the end, the largest joint error from the last point, rad")
    start_with_scene: bool = False
    reason: str | None = Field(default=None, description="why it was aborted or failed")


# ----------------------------------------------------------------------------------- streams


class StreamFrame(_Input):
    """A frame a client sends on /v1/ws/trajectory.

    ``{"type": "start", "space": "hand"|"joint", "start_with_scene": false}`` opens the
    stream (optional: by default the space follows the first point); ``{"type": "point",
    "t_s": ..., "hand_m": ..., "alpha_rad": ...}`` (or ``joints_rad``) adds a point, t_s
    counted on the control clock from the stream's first point; ``{"type": "keepalive"}``
    only feeds the watchdog; ``{"type": "end"}`` closes the stream, and the arm finishes the
    points it has. Any frame resets the watchdog.
    """

    type: Literal["start", "point", "keepalive", "end"] = "point"
    space: Literal["hand", "joint"] | None = None
    start_with_scene: Flag = False
    t_s: TimeS | None = None
    hand_m: PointM | None = None
    alpha_rad: Finite | None = None
    joints_rad: dict[str, Finite] | None = None

    def point(self) -> TrajectoryPoint:
        """The frame as a :class:`TrajectoryPoint` (raises pydantic's ValidationError)."""
        return TrajectoryPoint.model_validate(
            {"t_s": self.t_s, "hand_m": self.hand_m, "alpha_rad": self.alpha_rad,
             "joints_rad": self.joints_rad})


class StreamAck(_Output):
    """The server's answer to each frame on /v1/ws/trajectory."""

    type: Literal["ack", "error", "aborted", "done"]
    index: int | None = Field(default=None, description="the point's index in the stream")
    trajectory_id: str | None = None
    accepted: bool = True
    message: str | None = None
    detail: list[ErrorItem] = []


class ContactEvent(_Output):
    """One contact episode between the subject's limb and an object of the scene (SPEC
    section 4), reported once, when it begins."""

    seq: int
    kind: ContactKind
    t_s: float = Field(description="scene clock at the contact, s")
    control_time_s: float
    link: Literal["upper_arm", "forearm", "foil"]
    object: str = Field(description="'body', 'blade' or 'obstacles[i]'")
    point_m: tuple[float, float] = Field(description="the touched point on the object, in P, m")
    height_m: float = Field(description="x2 of the contact point, m above the shoulder")
    height_fraction: float | None = Field(default=None, description="on the body: 0 feet, 1 top of "
                                          "the head")
    lethality: float | None = Field(default=None, description="attack: L at the touched height")
    foil_fraction: float | None = Field(
        default=None, description="where on the foil, 0 hand, 1 tip")
    trajectory_id: str | None = None


class TelemetryJoint(_Output):
    name: str
    position_rad: float
    velocity_rad_s: float
    load: float | None = None
    voltage_v: float | None = None
    temperature_c: float | None = None
    error: str | None = None
    fault: str | None = Field(
        default=None, description="why the joint refuses commands, if it does")


class BaseState(_Output):
    """The wheeled base: the shoulder's offset along the piste (x1) from where the base
    started, its heading and velocity. ``mode`` "none" where the settings have no base."""

    mode: Literal["none", "virtual", "pioneer"]
    position_m: float = Field(description="offset along x1 from the start, m")
    heading_rad: float = Field(description="heading, rad (0: facing the opponent, +x1)")
    velocity_m_s: float = Field(description="velocity along x1, m/s")
    goal_m: float | None = Field(default=None, description="target of a move, m")
    commanded_m_s: float = Field(default=0.0, description="velocity the server asks for, m/s")
    moving: bool = False
    limits_m: tuple[float, float] = (0.0, 0.0)
    max_speed_m_s: float = Field(default=0.0, description="the fastest the server lets it go, "
                                 "m/s (0 without a base)")
    max_accel_m_s2: float = Field(default=0.0, description="its ramps and braking, m/s² (0 "
                                  "without a base)")
    fault: str | None = None


class BaseVelocityCommand(_Input):
    velocity_m_s: Finite = Field(description="along x1, m/s; within ±max_speed_m_s")
    duration_s: DurationS | None = Field(default=None, description="stop after this long, s")


class BaseMoveCommand(_Input):
    distance_m: Finite = Field(description="along x1 from where the base is, m")


class Telemetry(_Output):
    """A frame of /v1/ws/telemetry, sent at ``telemetry_rate_hz``."""

    type: Literal["telemetry"] = "telemetry"
    t_s: float = Field(description="control clock, s")
    wall_time_s: float = Field(description="server's Unix time when the state was read, s")
    step: int
    frame: int = Field(default=0, description="the frame's number at its rate, one more each "
                       "period: a jump of more than one is a frame this client was not sent "
                       "(it read too slowly, or the server stalled)")
    joints: list[TelemetryJoint]
    hand_m: tuple[float, float]
    tip_m: tuple[float, float]
    scene_t_s: float | None = None
    trajectory_id: str | None = None
    estopped: bool = False
    base: BaseState | None = Field(default=None, description="the wheeled base, if any")
    events: list[ContactEvent] = Field(default=[], description="events since the previous frame")
    opponent: OpponentObservation | None = Field(
        default=None, description="the opponent as a sensor sees it: the latest observation "
        "(the simulated scene's, or an external tracker's), None when there is none")


class SceneStatus(_Output):
    loaded: bool
    name: str | None = None
    running: bool = False
    t_s: float = Field(default=0.0, description="scene clock, s")
    horizon_s: float | None = None
    parry_time_s: float | None = Field(default=None, description="the first parry, s")
    parry_times_s: list[float] = Field(default=[], description="every parry, in order, s")
    body_m: tuple[float, float, float, float] | None = Field(
        default=None, description="(x front, x back, feet, top) now, m")
    blade_m: list[tuple[float, float]] | None = Field(
        default=None, description="blade points now, m; None when out of P")
    puppet: bool = Field(default=False, description="the blade is a person's puppet, moved "
                         "by PUT /v1/scene/puppet (issue 16 part 7)")


class StopStatus(_Output):
    estopped: bool
    aborted: list[str] = Field(default=[], description="ids of the trajectories the stop aborted")


# ------------------------------------------------------------------ planned chains (the brain)


class _Plan(BaseModel):
    """A planned chain as the brain writes it (``chain.json``, the semantic memory, ``brain
    strategy --json``) and reads it back: strict, so that a file written by another version
    is refused naming the field rather than misread."""

    model_config = ConfigDict(extra="forbid")


class JointTrajectoryPointMsg(_Plan):
    """One point of :class:`ChainTrajectoryMsg`, as ``trajectory_msgs/JointTrajectoryPoint``."""

    positions: list[Finite] = Field(description="joint angles in the order of joint_names, rad")
    velocities: list[Finite] | None = Field(
        default=None, description="joint velocities in the order of joint_names, rad/s")
    time_from_start_s: NonNegative = Field(description="time from the chain's start, s")


class ChainTrajectoryMsg(_Plan):
    """A chain's joint motion shaped like ROS ``trajectory_msgs/JointTrajectory``: the joint
    names once, then points with positions (rad), optional velocities (rad/s) and their time
    from the start (s, scene time: the scene starts with the trajectory) — plus the planned
    instants of the parries and of the hit."""

    joint_names: Annotated[list[str], Field(min_length=1)]
    points: Annotated[list[JointTrajectoryPointMsg], Field(min_length=1)]
    parry_times_s: list[NonNegative] = Field(
        default=[], description="planned instants of the parries' contacts, s")
    hit_time_s: NonNegative = Field(description="planned instant of the hit, s")

    @model_validator(mode="after")
    def _consistent(self) -> ChainTrajectoryMsg:
        n = len(self.joint_names)
        for i, p in enumerate(self.points):
            if len(p.positions) != n:
                raise ValueError(f"points[{i}].positions: {len(p.positions)} values for "
                                 f"{n} joint_names")
            if p.velocities is not None and len(p.velocities) != n:
                raise ValueError(f"points[{i}].velocities: {len(p.velocities)} values for "
                                 f"{n} joint_names")
            if i and not p.time_from_start_s > self.points[i - 1].time_from_start_s:
                raise ValueError(f"points[{i}].time_from_start_s: {p.time_from_start_s} s must "
                                 "be greater than the point before's")
        return self


class PlannedMotif(_Plan):
    """One motif of a planned chain: a parry ("defence") or the attack that ends it."""

    kind: Literal["defence", "attack"]
    cell: tuple[int, int, int] = Field(description="lattice cell (a, b, k)")
    time_s: float = Field(description="scene time its map reaches the cell, s")
    contact_s: float = Field(description="scene time of its planned contact, s")
    imminence: float | None = None
    lethality: float | None = Field(default=None, description="eq 23 for the last parry; "
                                    "L of the cell for the attack")
    versatility: float | None = None
    attributes: str | None = Field(default=None, description="semantic attributes, e.g. 'IV'")
    riposte_time_s: float | None = Field(default=None,
                                         description="the attack's G in its own map, s")


class PlannedChain(_Plan):
    """The chain a strategy chose (eqs 20–25): its motifs, its fitness for the motivation,
    and its joint trajectory; no motifs when none could be executed."""

    steps: int = Field(ge=1, le=4, description="motifs per chain")
    motifs: list[PlannedMotif] = []
    fitness: float = Field(default=0.0, description="eq 25 of the chain")
    features: dict[str, float | str] | None = None
    motivation: dict[str, float] | None = None
    trajectory: ChainTrajectoryMsg | None = None


# ------------------------------------------------------------------------- observed opponent


class OpponentObservation(_Input):
    """The opponent at one instant as a sensor sees it (issue 16): what the simulated scene
    reports in telemetry, and what an external tracker posts to ``POST /v1/opponent`` in
    robot mode. Present state only, never the motion to come.

    ``t_s`` is the scene clock (the simulated scene's, or the tracker's own, counted from the
    start of its bout); it increases from one observation to the next."""

    t_s: NonNegative = Field(description="scene clock of the observation, s")
    body_m: tuple[Finite, Finite, Finite, Finite] | None = Field(
        default=None, description="(x front, x back, feet, top) of the body, m; None unseen")
    blade_m: Annotated[list[PointM], Field(min_length=1, max_length=2)] | None = Field(
        default=None, description="the blade where it crosses P: 1 point or a segment's 2 "
        "(hand, tip), m; None when out of P")
    source: Literal["simulation", "tracker"] = "tracker"

    @model_validator(mode="after")
    def _boxed(self) -> OpponentObservation:
        if self.body_m is not None:
            x0, x1, y0, y1 = self.body_m
            if not (x0 < x1 and y0 < y1):
                raise ValueError(f"body_m: need x front < x back and feet < top, got "
                                 f"{self.body_m}")
        return self


class OpponentAccepted(_Output):
    """Answer to ``POST /v1/opponent``."""

    accepted: int = Field(description="observations held since the feed was last reset")
    t_s: float = Field(description="the latest observation's scene clock, s")


Telemetry.model_rebuild()


# ------------------------------------------------------------ a person plays the opponent


PUPPET_SPEED_M_S = 2.0
"""The puppet blade's speed cap (issue 16 part 7): no point of the blade moves faster than
this, m/s, whatever poses are posted — the Avatar moves the blade towards the latest posted
pose at most this fast each control tick. 2 m/s covers the generator's fastest family
(``flash``, 1.5–2 m/s) and keeps a blade posted far away from being teleported through the
foil between two contact queries."""
PUPPET_REACH_M = 3.0
"""A posted blade point must lie within this distance of the shoulder along each axis, m."""
PUPPET_LENGTH_TOLERANCE_M = 0.002
"""A posted segment keeps the scene's blade length to within this, m (the blade is rigid)."""


PUPPET_DELAY_S = 0.1
"""The puppet plays a pose stamped ``t_s`` this long after the earliest it could have
arrived (a jitter buffer, s): what PyBullet sees is the person's motion on the person's clock,
not the network's and the machine's timing."""


class PuppetPose(_Input):
    """Where a person puts the opponent's blade (``PUT /v1/scene/puppet``): the pose the
    puppet goes to, at most :data:`PUPPET_SPEED_M_S` fast. ``blade_m`` null takes the blade
    out of P (the pass is over; after a parry, the next pass starts from a null pose).

    ``t_s`` (optional) is when the person made the pose on the sender's own clock (the live
    page: the pointer event's time stamp): the Avatar plays it at ``t_s`` + offset +
    :data:`PUPPET_DELAY_S` on its control clock, the offset the least (arrival − ``t_s``) seen
    since the puppet scene was loaded; without ``t_s`` a pose is played on arrival. Stamps
    increase from one pose to the next."""

    blade_m: Annotated[list[PointM], Field(min_length=1, max_length=2)] | None = Field(
        description="the blade where it crosses P: 1 point or a segment's 2 (hand, tip), m; "
        "null: out of P")
    t_s: NonNegative | None = Field(default=None, description="when the pose was made, on "
                                    "the sender's clock, s")


class PuppetStatus(_Output):
    """Answer to ``PUT /v1/scene/puppet``: what became of the pose (present state only)."""

    accepted: int = Field(description="poses accepted since the puppet scene was loaded")
    in_plane: bool = Field(description="whether the blade is in P now")
    parried: bool = Field(description="the blade was parried in this pass: it stays out of P "
                          "until a null pose starts the next")
    late: int = Field(default=0, description="stamped poses that arrived after their time to "
                      "play (later than the jitter buffer allows): played on arrival")


class BladeSample(_Input):
    """The brain's predicted blade at one instant of the scene clock."""

    t_s: Finite = Field(description="scene clock, s")
    blade_m: Annotated[list[PointM], Field(min_length=1, max_length=2)]


class FoilSample(_Input):
    """The planned chain's hand and foil tip at one instant of the scene clock."""

    t_s: Finite = Field(description="scene clock, s")
    hand_m: PointM
    tip_m: PointM


BoutPhase = Literal["watching", "detected", "streamed", "late", "over"]
MAX_BOUT_SAMPLES = 64


class BoutAnnotation(_Input):
    """What the brain decided in the bout it fences now (``PUT /v1/bout``, shown by the live
    page): posted by ``brain fence`` after each step, off its decision path. Scene-clock times
    in s; the latency on the brain's wall clock."""

    bout: Annotated[int, Field(strict=True, ge=1)]
    phase: BoutPhase
    budget_s: Positive
    detection_t_s: Finite | None = None
    decision_latency_s: NonNegative | None = Field(
        default=None, description="attack detected → first point of the chain streamed, s")
    predicted_kind: Literal["arc", "thrust"] | None = None
    predicted_blade: Annotated[list[BladeSample], Field(max_length=MAX_BOUT_SAMPLES)] = []
    chain: Annotated[list[FoilSample], Field(max_length=MAX_BOUT_SAMPLES)] = Field(
        default=[], description="the planned chain's foil, sampled")
    planned_parry_s: Finite | None = None
    planned_hit_s: Finite | None = None
    parry_s: Finite | None = Field(default=None, description="the parry that happened")
    hit_s: Finite | None = Field(default=None, description="the hit that happened")
    ok: bool | None = None
    problems: Annotated[list[Annotated[str, Field(max_length=300)]],
                        Field(max_length=10)] = []
