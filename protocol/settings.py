"""The Avatar's settings: a TOML text file read at start (paper section 2.4).

The file holds the limb's segment lengths, the joints with their limits and speeds, the mode
(``virtual``: a PyBullet model; ``robot``: Dynamixel servos) and, for the robot, the servo bus.
All quantities are SI: metres, radians, seconds, hertz. See ``config/virtual.toml`` and
``config/poppy-torso.toml`` for annotated examples.

:func:`load_settings` turns every problem with a file into one :class:`SettingsError` whose
message names the file, the key and the reason.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from protocol.errors import SettingsError
from protocol.kinematics import JOINT_NAMES, Limb

REPO_ROOT = Path(__file__).resolve().parents[1]


def config_dir() -> Path:
    """The folder of the default settings and example scenarios: ``config/`` of the checkout
    when this module runs from one, else the installed package data (``fencing_avatar_config``,
    see setup.py)."""
    here = REPO_ROOT / "config"
    if (here / "virtual.toml").is_file():
        return here
    from importlib.resources import files

    return Path(str(files("fencing_avatar_config")))


DEFAULT_SETTINGS = config_dir() / "virtual.toml"
SETTINGS_ENV = "AVATAR_SETTINGS"

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class LimbSettings(_Strict):
    """Segment lengths, m."""

    upper_arm_m: PositiveFloat
    forearm_m: PositiveFloat
    foil_m: PositiveFloat


class ServoSettings(_Strict):
    """One Dynamixel servo driving a joint.

    The joint angle q (the paper's φ, θ or α) and the servo's own angle s (0 at its centre
    position) are related by ``s = direction · (q − zero_offset_rad)``.
    """

    id: Annotated[int, Field(ge=0, le=252)]
    model: Literal["MX-28", "AX-12", "XM430-W350"]
    zero_offset_rad: FiniteFloat = 0.0
    direction: Literal[1, -1] = 1


class JointSettings(_Strict):
    limits_rad: tuple[FiniteFloat, FiniteFloat]
    max_speed_rad_s: PositiveFloat
    # the jerk-limited goals of server/control/smoothing.py: every joint gives both, or none
    max_acceleration_rad_s2: PositiveFloat | None = None
    max_jerk_rad_s3: PositiveFloat | None = None
    home_rad: FiniteFloat | None = None
    servo: ServoSettings | None = None

    @model_validator(mode="after")
    def _ordered(self) -> JointSettings:
        lo, hi = self.limits_rad
        if not lo < hi:
            raise ValueError(f"limits_rad: lower limit {lo} must be below upper limit {hi}")
        if hi - lo > 2 * math.pi + 1e-12:
            raise ValueError(f"limits_rad: span {hi - lo:.4f} rad exceeds one turn (2π)")
        if self.home_rad is not None and not lo <= self.home_rad <= hi:
            raise ValueError(f"home_rad: {self.home_rad} lies outside limits_rad [{lo}, {hi}]")
        if (self.max_acceleration_rad_s2 is None) != (self.max_jerk_rad_s3 is None):
            missing = ("max_jerk_rad_s3" if self.max_jerk_rad_s3 is None
                       else "max_acceleration_rad_s2")
            raise ValueError(f"{missing}: jerk-limited goals need both max_acceleration_rad_s2 "
                             "and max_jerk_rad_s3")
        return self

    @property
    def smoothed(self) -> bool:
        return self.max_jerk_rad_s3 is not None


class JointsSettings(_Strict):
    shoulder: JointSettings
    elbow: JointSettings
    wrist: JointSettings

    @model_validator(mode="after")
    def _ranges(self) -> JointsSettings:
        lo, hi = self.elbow.limits_rad
        if lo < 0 or hi > math.pi + 1e-12:
            raise ValueError(
                f"elbow.limits_rad: [{lo}, {hi}] must lie within [0, π]: θ is the interior "
                "angle of the elbow (π = straight arm)"
            )
        lo, hi = self.wrist.limits_rad
        if lo <= -math.pi or hi >= math.pi:
            raise ValueError(f"wrist.limits_rad: [{lo}, {hi}] must lie within (−π, π)")
        smoothed = [name for name, j in self.items() if j.smoothed]
        if smoothed and len(smoothed) != len(JOINT_NAMES):
            plain = next(name for name, j in self.items() if not j.smoothed)
            raise ValueError(f"{plain}.max_acceleration_rad_s2: jerk-limited goals are set for "
                             f"{', '.join(smoothed)}: give every joint its acceleration and "
                             "jerk limits, or none")
        return self

    @property
    def smoothed(self) -> bool:
        """Jerk-limited goals (every joint has acceleration and jerk limits)."""
        return all(j.smoothed for _, j in self.items())

    def items(self) -> list[tuple[str, JointSettings]]:
        return [(name, getattr(self, name)) for name in JOINT_NAMES]


class BusSettings(_Strict):
    """The serial bus of the servos (robot mode)."""

    port: str = Field(min_length=1)
    baud_rate: Literal[9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000] = 1000000
    protocol: float = 1.0
    timeout_ms: PositiveFloat = 34.0
    retries: Annotated[int, Field(ge=0, le=10)] = 2

    @model_validator(mode="after")
    def _known_protocol(self) -> BusSettings:
        if self.protocol not in (1.0, 2.0):
            raise ValueError(f"protocol: must be 1.0 or 2.0, got {self.protocol}")
        return self


class BaseSettings(_Strict):
    """The wheeled base the arm stands on (the paper's Pioneer 3DX), moving along the piste
    (world x, the plane's x1). ``virtual``: a PyBullet body carrying the limb; ``pioneer``:
    a Pioneer over its serial P2OS/ARCOS protocol (``port``...).

    Positions are the shoulder's offset along x1 from where the base started (m); the
    server keeps it within ``limits_m`` and the motion within the speed and acceleration."""

    mode: Literal["virtual", "pioneer"]
    max_speed_m_s: Annotated[float, Field(gt=0, le=1.5, allow_inf_nan=False)] = 0.5
    max_accel_m_s2: Annotated[float, Field(gt=0, le=5.0, allow_inf_nan=False)] = 0.5
    limits_m: tuple[FiniteFloat, FiniteFloat] = (-1.0, 1.0)
    # pioneer only
    port: str | None = None
    baud_rate: Literal[9600, 19200, 38400, 57600, 115200] = 9600
    timeout_s: PositiveFloat = 0.1
    retries: Annotated[int, Field(ge=0, le=10)] = 2
    sip_timeout_s: PositiveFloat = 0.5
    reconnect_interval_s: PositiveFloat = 0.5

    @model_validator(mode="after")
    def _valid(self) -> BaseSettings:
        lo, hi = self.limits_m
        if not lo <= 0.0 <= hi or lo == hi:
            raise ValueError(f"limits_m: [{lo}, {hi}] must contain the start position 0 "
                             "and have a positive span")
        if self.mode == "pioneer" and not self.port:
            raise ValueError("port: a pioneer base needs its serial port")
        return self


class AvatarSettings(_Strict):
    mode: Literal["virtual", "robot"]
    control_rate_hz: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = 100.0
    telemetry_rate_hz: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] = 50.0
    realtime: bool = True
    gui: bool = False
    watchdog_timeout_s: PositiveFloat = 0.25
    shoulder_height_m: PositiveFloat = 1.4
    # PUT /v1/scene withholds the opponent's script by default (a PUT's ?observe_only=
    # overrides it either way); false: only with ?observe_only=true (issue 16)
    observe_only: bool = False
    # the control loop and its backend in a process of their own, out of the web server's
    # GIL (issue 17; server/control/process.py, docs/controller.md); false: a thread of the
    # web server's process
    control_process: bool = False


class ServerSettings(_Strict):
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8000
    token_env: str = "AVATAR_TOKEN"
    # origins other than the page's own that browsers may call the API from (CORS)
    cors_origins: list[str] = []
    # names other than the listening address that requests may give as their Host (a DNS
    # name of the lab's, a compose service's name): every other Host is refused, against DNS
    # rebinding (see server/auth.py)
    allowed_hosts: list[str] = []
    # what one client can make the server hold (see server/limits.py)
    max_body_bytes: Annotated[int, Field(ge=1024)] = 2 * 1024 * 1024
    ws_max_message_bytes: Annotated[int, Field(ge=256)] = 64 * 1024
    ws_max_frames_per_s: PositiveFloat = 500.0


class MemorySettings(_Strict):
    db_path: str = "out/memory.db"


class Settings(_Strict):
    avatar: AvatarSettings
    limb: LimbSettings
    joints: JointsSettings
    bus: BusSettings | None = None
    base: BaseSettings | None = None
    server: ServerSettings = ServerSettings()
    memory: MemorySettings = MemorySettings()

    @model_validator(mode="after")
    def _robot_needs_bus(self) -> Settings:
        if self.avatar.mode == "robot":
            if self.bus is None:
                raise ValueError("bus: a [bus] table is required in robot mode")
            missing = [name for name, j in self.joints.items() if j.servo is None]
            if missing:
                raise ValueError(
                    "joints: robot mode needs a [joints.NAME.servo] table for "
                    + ", ".join(missing)
                )
            ids = [j.servo.id for _, j in self.joints.items() if j.servo is not None]
            if len(set(ids)) != len(ids):
                raise ValueError(f"joints: servo ids must be distinct, got {ids}")
        # realtime = false runs the control clock as fast as the computer can: a real arm or
        # base would move faster than commanded (past its speed limits per wall second)
        if not self.avatar.realtime and self.avatar.mode == "robot":
            raise ValueError("avatar.realtime: robot mode needs realtime = true (with false "
                             "the clock runs faster than the wall clock, and the servos with it)")
        if not self.avatar.realtime and self.base is not None and self.base.mode == "pioneer":
            raise ValueError("avatar.realtime: a pioneer base needs realtime = true (with "
                             "false the clock runs faster than the wall clock, and its "
                             "commands' durations with it)")
        if self.base is not None and self.base.mode == "virtual" and self.avatar.mode != "virtual":
            raise ValueError("base.mode: a virtual base needs avatar.mode = 'virtual'")
        return self

    def limb_model(self) -> Limb:
        """The :class:`~protocol.kinematics.Limb` these settings describe."""
        j = self.joints
        return Limb(
            upper_arm=self.limb.upper_arm_m,
            forearm=self.limb.forearm_m,
            foil=self.limb.foil_m,
            limits=(j.shoulder.limits_rad, j.elbow.limits_rad, j.wrist.limits_rad),
        )

    def home(self) -> tuple[float, float, float]:
        """Start configuration (φ, θ, α): each joint's ``home_rad``, else its mid-range."""
        out = []
        for _, j in self.joints.items():
            lo, hi = j.limits_rad
            out.append(j.home_rad if j.home_rad is not None else (lo + hi) / 2)
        return (out[0], out[1], out[2])


def format_validation_error(source: str, err: ValidationError) -> str:
    """One message naming the source, each key and its reason."""
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        kind = e["type"]
        if kind == "missing":
            reason = "missing required key"
        elif kind == "extra_forbidden":
            reason = "unknown key (check its spelling)"
        else:
            reason = e["msg"].removeprefix("Value error, ")
            if kind != "value_error" and "input" in e:
                reason += f" (got {e['input']!r})"
        lines.append(f"{source}: {key}: {reason}")
    return "\n".join(lines)


def parse_settings(data: dict[str, Any], source: str = "<settings>") -> Settings:
    try:
        return Settings.model_validate(data)
    except ValidationError as err:
        raise SettingsError(format_validation_error(source, err)) from None


def read_text_file(path: str | os.PathLike[str], what: str) -> str:
    """The text of a settings or scenario file; a missing or unreadable one is a
    :class:`SettingsError` naming the file (``what``: "settings", "scenario")."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SettingsError(f"{p}: no such {what} file") from None
    except OSError as err:
        raise SettingsError(f"{p}: cannot read: {err.strerror}") from None


def load_settings(path: str | os.PathLike[str]) -> Settings:
    """Read and validate a TOML settings file.

    Raises:
        SettingsError: the file is missing, is not TOML, or fails validation; the message
            names the file, the key and the reason.
    """
    p = Path(path)
    text = read_text_file(p, "settings")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SettingsError(f"{p}: not valid TOML: {err}") from None
    return parse_settings(data, str(p))


def resolve_settings_path(option: str | os.PathLike[str] | None = None) -> Path:
    """Where the settings come from: the ``--settings`` option, else ``$AVATAR_SETTINGS``,
    else ``config/virtual.toml`` of this repository."""
    if option:
        return Path(option)
    env = os.environ.get(SETTINGS_ENV)
    if env:
        return Path(env)
    return DEFAULT_SETTINGS
