"""Dynamixel control tables as data, and the unit conversions of their registers.

Sources (ROBOTIS e-manual, emanual.robotis.com):

* MX-28 (protocol 1.0 firmware): docs/en/dxl/mx/mx-28/ — model number 29; 4096 ticks per
  turn (0.088°/tick), centre 2048; Moving Speed and Present Speed 0.114 rpm per unit, bit 10
  of Present Speed/Load is the direction (set: clockwise); Present Load about 0.1 % of the
  maximum torque per unit; voltage 0.1 V; no-load speed 55 rpm at 12 V.
* AX-12(A): docs/en/dxl/ax/ax-12a/ — model number 12; 0–1023 over 300° (0.29°/tick), centre
  512; 0.111 rpm per speed unit; same register layout as the MX-28 for what we use; no-load
  speed 59 rpm at 12 V. The AX series does not answer protocol 1.0 Bulk Read (MX and X only,
  ROBOTIS SDK documentation of ``bulkReadTx``).
* XM430-W350 (protocol 2.0): docs/en/dxl/x/xm430-w350/ — model number 1020; 4096 ticks per
  turn, centre 2048 (position control mode); Profile Velocity and Present Velocity 0.229 rpm
  per unit (signed 32 bit); Present Current 2.69 mA per unit (signed 16 bit); Present Input
  Voltage 0.1 V (16 bit); Hardware Error Status at 70; default Velocity Limit 200 units;
  default Current Limit 1193 units; no-load speed 46 rpm at 12 V.

Angles: the servo's own angle ``s`` is 0 at its centre tick and grows with the ticks
(counter-clockwise seen from the horn); the joint angle ``q`` of the settings is related by
``s = direction · (q − zero_offset_rad)`` (see :class:`protocol.settings.ServoSettings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RPM_TO_RAD_S = 2 * math.pi / 60


@dataclass(frozen=True)
class Register:
    """One entry of a control table: address and size in bytes."""

    address: int
    size: int


@dataclass(frozen=True)
class ControlTable:
    """The registers and units of one Dynamixel model that this driver uses.

    Attributes:
        model: the settings' model name.
        model_number: what the servo reports at address 0 (and in a 2.0 ping).
        protocol: 1.0 or 2.0.
        min_tick, max_tick: the position range of joint (position control) mode.
        centre_tick: the tick of servo angle 0.
        rad_per_tick: angular resolution, rad.
        speed_unit_rpm: rpm per unit of the speed registers (moving/profile and present).
        no_load_speed_rpm: the fastest the horn turns at 12 V (the emulator's cap).
        max_speed_units: the largest value of the goal speed register this driver writes.
        load_unit: fraction of the maximum torque per unit of Present Load (1.0 models).
        current_unit_a: amperes per unit of Present Current (2.0 models).
        current_limit_units: default Current Limit, the full scale of ``load`` on 2.0 models.
        supports_bulk_read: answers Bulk Read (protocol 1.0: MX only).
        telemetry: the contiguous block read every cycle (present current/load … temperature).
    """

    model: str
    model_number: int
    protocol: float
    min_tick: int
    max_tick: int
    centre_tick: int
    rad_per_tick: float
    speed_unit_rpm: float
    no_load_speed_rpm: float
    max_speed_units: int
    id: Register
    baud_rate: Register
    torque_enable: Register
    goal_position: Register
    goal_speed: Register  # Moving Speed (1.0) or Profile Velocity (2.0)
    present_position: Register
    present_speed: Register
    present_load: Register  # Present Load (1.0) or Present Current (2.0)
    present_voltage: Register
    present_temperature: Register
    hardware_error: Register | None  # 2.0 only: Hardware Error Status
    load_unit: float = 0.0
    current_unit_a: float = 0.0
    current_limit_units: int = 0
    supports_bulk_read: bool = True

    @property
    def goal_block(self) -> Register:
        """Goal position and goal speed as one block for a single Sync Write."""
        start = min(self.goal_position.address, self.goal_speed.address)
        end = max(self.goal_position.address + self.goal_position.size,
                  self.goal_speed.address + self.goal_speed.size)
        assert end - start == self.goal_position.size + self.goal_speed.size, "not contiguous"
        return Register(start, end - start)

    @property
    def telemetry(self) -> Register:
        regs = (self.present_position, self.present_speed, self.present_load,
                self.present_voltage, self.present_temperature)
        start = min(r.address for r in regs)
        end = max(r.address + r.size for r in regs)
        return Register(start, end - start)

    @property
    def rad_s_per_speed_unit(self) -> float:
        return self.speed_unit_rpm * RPM_TO_RAD_S


MX_28 = ControlTable(
    model="MX-28", model_number=29, protocol=1.0,
    min_tick=0, max_tick=4095, centre_tick=2048, rad_per_tick=2 * math.pi / 4096,
    speed_unit_rpm=0.114, no_load_speed_rpm=55.0, max_speed_units=1023,
    id=Register(3, 1), baud_rate=Register(4, 1), torque_enable=Register(24, 1),
    goal_position=Register(30, 2), goal_speed=Register(32, 2),
    present_position=Register(36, 2), present_speed=Register(38, 2),
    present_load=Register(40, 2), present_voltage=Register(42, 1),
    present_temperature=Register(43, 1), hardware_error=None,
    load_unit=0.001, supports_bulk_read=True,
)

AX_12 = ControlTable(
    model="AX-12", model_number=12, protocol=1.0,
    # 0–1023 over 300°: 1024 steps of 300/1024°, centre 512 (150°)
    min_tick=0, max_tick=1023, centre_tick=512, rad_per_tick=math.radians(300.0) / 1024,
    speed_unit_rpm=0.111, no_load_speed_rpm=59.0, max_speed_units=1023,
    id=Register(3, 1), baud_rate=Register(4, 1), torque_enable=Register(24, 1),
    goal_position=Register(30, 2), goal_speed=Register(32, 2),
    present_position=Register(36, 2), present_speed=Register(38, 2),
    present_load=Register(40, 2), present_voltage=Register(42, 1),
    present_temperature=Register(43, 1), hardware_error=None,
    load_unit=0.001, supports_bulk_read=False,
)

XM430_W350 = ControlTable(
    model="XM430-W350", model_number=1020, protocol=2.0,
    min_tick=0, max_tick=4095, centre_tick=2048, rad_per_tick=2 * math.pi / 4096,
    # Profile Velocity above the Velocity Limit (default 200) is not useful: stay below it
    speed_unit_rpm=0.229, no_load_speed_rpm=46.0, max_speed_units=200,
    id=Register(7, 1), baud_rate=Register(8, 1), torque_enable=Register(64, 1),
    goal_position=Register(116, 4), goal_speed=Register(112, 4),
    present_position=Register(132, 4), present_speed=Register(128, 4),
    present_load=Register(126, 2), present_voltage=Register(144, 2),
    present_temperature=Register(146, 1), hardware_error=Register(70, 1),
    current_unit_a=0.00269, current_limit_units=1193, supports_bulk_read=True,
)

CONTROL_TABLES: dict[str, ControlTable] = {t.model: t for t in (MX_28, AX_12, XM430_W350)}
MODEL_BY_NUMBER: dict[int, str] = {t.model_number: t.model for t in CONTROL_TABLES.values()}

# Baud Rate register values (e-manual "Baud Rate" tables). 1.0 models: rate = 2 Mbps / (n + 1).
BAUD_REGISTER_1 = {9600: 207, 57600: 34, 115200: 16, 1000000: 1, 2000000: 0}
BAUD_REGISTER_2 = {9600: 0, 57600: 1, 115200: 2, 1000000: 3, 2000000: 4, 3000000: 5,
                   4000000: 6}

# Error byte of a protocol 1.0 status packet (bit value -> name).
ERROR_BITS_1 = {1: "input_voltage", 2: "angle_limit", 4: "overheating", 8: "range",
                16: "checksum", 32: "overload", 64: "instruction"}
# Hardware Error Status of protocol 2.0 servos (bit value -> name).
HARDWARE_ERROR_BITS_2 = {1: "input_voltage", 2: "motor_hall_sensor", 4: "overheating",
                         8: "motor_encoder", 16: "electrical_shock", 32: "overload"}
ALERT_BIT_2 = 0x80
# The low seven bits of a protocol 2.0 status packet's error byte: a number.
ERROR_NUMBERS_2 = {1: "result_fail", 2: "instruction", 3: "crc", 4: "data_range",
                   5: "data_length", 6: "data_limit", 7: "access"}
# Conditions of the servo itself (as opposed to a bad instruction): these fault the joint.
HARDWARE_FAULTS = frozenset({"input_voltage", "overheating", "overload", "motor_hall_sensor",
                             "motor_encoder", "electrical_shock"})


def control_table(model: str) -> ControlTable:
    try:
        return CONTROL_TABLES[model]
    except KeyError:
        raise ValueError(f"model: unknown Dynamixel model {model!r}; known: "
                         + ", ".join(CONTROL_TABLES)) from None


# --- positions -------------------------------------------------------------------------------

def joint_to_servo_rad(q: float, zero_offset_rad: float, direction: int) -> float:
    """Servo angle s (rad, 0 at the centre tick) of joint angle q: s = direction·(q − zero)."""
    return direction * (q - zero_offset_rad)


def servo_to_joint_rad(s: float, zero_offset_rad: float, direction: int) -> float:
    """Inverse of :func:`joint_to_servo_rad` (direction is ±1, its own inverse)."""
    return zero_offset_rad + direction * s


def rad_to_ticks(q: float, table: ControlTable, zero_offset_rad: float = 0.0,
                 direction: int = 1) -> int:
    """Goal Position ticks of joint angle q (rad), rounded to the nearest tick.

    Raises:
        ValueError: the angle lies outside the servo's position range; the message names the
            angle, the ticks and the range.
    """
    s = joint_to_servo_rad(q, zero_offset_rad, direction)
    ticks = table.centre_tick + round(s / table.rad_per_tick)
    if not table.min_tick <= ticks <= table.max_tick:
        raise ValueError(f"{q:.4f} rad is {ticks} ticks on the {table.model}, outside its range "
                         f"[{table.min_tick}, {table.max_tick}]")
    return ticks


def ticks_to_rad(ticks: int, table: ControlTable, zero_offset_rad: float = 0.0,
                 direction: int = 1) -> float:
    """Joint angle (rad) of a Present/Goal Position value."""
    s = (ticks - table.centre_tick) * table.rad_per_tick
    return servo_to_joint_rad(s, zero_offset_rad, direction)


# --- speeds ----------------------------------------------------------------------------------

def rad_s_to_speed_units(speed_rad_s: float, table: ControlTable) -> int:
    """Goal speed register (Moving Speed / Profile Velocity) for a speed magnitude, rad/s.

    Never 0: on these servos 0 means "as fast as possible" (1.0: no speed control; 2.0:
    infinite profile velocity). Clamped to ``[1, max_speed_units]``.
    """
    if not speed_rad_s > 0 or math.isinf(speed_rad_s):
        raise ValueError(f"speed: {speed_rad_s} rad/s must be positive and finite")
    units = round(speed_rad_s / table.rad_s_per_speed_unit)
    return max(1, min(table.max_speed_units, units))


def speed_units_to_rad_s(units: int, table: ControlTable) -> float:
    """Magnitude (rad/s) of a goal speed register value (0 is returned as 0.0)."""
    return units * table.rad_s_per_speed_unit


def _signed(raw: int, bits: int) -> int:
    return raw - (1 << bits) if raw & (1 << (bits - 1)) else raw


def decode_present_speed(raw: int, table: ControlTable, direction: int = 1) -> float:
    """Joint velocity (rad/s) from Present Speed (1.0: bit 10 set = clockwise = negative;
    2.0: signed 32 bit)."""
    if table.protocol == 1.0:
        units = -(raw & 0x3FF) if raw & 0x400 else raw & 0x3FF
    else:
        units = _signed(raw, 32)
    return direction * units * table.rad_s_per_speed_unit


def encode_present_speed(speed_rad_s: float, table: ControlTable, direction: int = 1) -> int:
    """Inverse of :func:`decode_present_speed` (what a servo reports; used by the emulator)."""
    units = round(direction * speed_rad_s / table.rad_s_per_speed_unit)
    if table.protocol == 1.0:
        mag = min(abs(units), 0x3FF)
        return mag | 0x400 if units < 0 else mag
    return units & 0xFFFFFFFF


# --- load, voltage, temperature --------------------------------------------------------------

def decode_load(raw: int, table: ControlTable, direction: int = 1) -> float:
    """Signed fraction of the maximum torque, in the joint's sense.

    1.0 models: Present Load, bit 10 the direction (set: clockwise), about 0.1 % per unit.
    2.0 models: Present Current over the default Current Limit.
    """
    if table.protocol == 1.0:
        units = -(raw & 0x3FF) if raw & 0x400 else raw & 0x3FF
        return direction * units * table.load_unit
    return direction * _signed(raw, 16) / table.current_limit_units


def decode_current_a(raw: int, table: ControlTable, direction: int = 1) -> float | None:
    """Motor current (A) of 2.0 models (Present Current × 2.69 mA); None on 1.0 models."""
    if table.protocol == 1.0:
        return None
    return direction * _signed(raw, 16) * table.current_unit_a


def decode_voltage(raw: int) -> float:
    """Present (Input) Voltage, 0.1 V per unit -> V."""
    return raw * 0.1


def decode_temperature(raw: int) -> float:
    """Present Temperature, 1 °C per unit."""
    return float(raw)


# --- error bits ------------------------------------------------------------------------------

def decode_status_error(error: int, protocol: float) -> tuple[str, ...]:
    """Names in the error byte of a status packet.

    1.0: one name per bit. 2.0: the number in the low seven bits, plus ``"alert"`` when bit 7
    says that the Hardware Error Status holds something (read it with
    :func:`decode_hardware_error`).
    """
    if protocol == 1.0:
        return tuple(name for bit, name in ERROR_BITS_1.items() if error & bit)
    names = []
    number = error & 0x7F
    if number:
        names.append(ERROR_NUMBERS_2.get(number, f"error_{number}"))
    if error & ALERT_BIT_2:
        names.append("alert")
    return tuple(names)


def decode_hardware_error(status: int) -> tuple[str, ...]:
    """Names of the bits set in a 2.0 Hardware Error Status register."""
    return tuple(name for bit, name in HARDWARE_ERROR_BITS_2.items() if status & bit)


def from_le(data: bytes | list[int], offset: int, size: int) -> int:
    """Little-endian unsigned integer of ``size`` bytes at ``offset``."""
    return int.from_bytes(bytes(data[offset:offset + size]), "little")
