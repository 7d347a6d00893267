"""Control tables and unit conversions: hand-worked values and round trips."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.backends.dynamixel.control_tables import (
    AX_12,
    CONTROL_TABLES,
    MX_28,
    XM430_W350,
    ControlTable,
    Register,
    decode_current_a,
    decode_hardware_error,
    decode_load,
    decode_present_speed,
    decode_status_error,
    decode_temperature,
    decode_voltage,
    encode_present_speed,
    rad_s_to_speed_units,
    rad_to_ticks,
    speed_units_to_rad_s,
    ticks_to_rad,
)

tables = st.sampled_from(list(CONTROL_TABLES.values()))
directions = st.sampled_from([1, -1])
offsets = st.floats(-math.pi, math.pi)


def test_model_numbers_and_layout() -> None:
    assert (MX_28.model_number, AX_12.model_number, XM430_W350.model_number) == (29, 12, 1020)
    # one Sync Write carries goal position and speed; one read carries the telemetry
    assert MX_28.goal_block == Register(30, 4) and AX_12.goal_block == Register(30, 4)
    assert XM430_W350.goal_block == Register(112, 8)
    assert MX_28.telemetry == Register(36, 8)
    assert XM430_W350.telemetry == Register(126, 21)
    assert (MX_28.torque_enable.address, XM430_W350.torque_enable.address) == (24, 64)
    assert XM430_W350.hardware_error == Register(70, 1)


@pytest.mark.parametrize(("table", "q", "offset", "direction", "ticks"), [
    (MX_28, 0.0, 0.0, 1, 2048),
    (MX_28, math.pi / 2, 0.0, 1, 3072),
    (MX_28, -math.pi / 2, 0.0, 1, 1024),
    # the poppy elbow: centre = straight arm (θ = π), bending turns the servo negative
    (MX_28, math.pi, math.pi, -1, 2048),
    (MX_28, math.pi / 2, math.pi, -1, 3072),
    (XM430_W350, -math.pi, 0.0, 1, 0),
    # AX-12: 1024 steps over 300°: −150° is tick 0, +60° is 512 + 204.8 -> 717
    (AX_12, math.radians(-150), 0.0, 1, 0),
    (AX_12, math.radians(60), 0.0, 1, 717),
    (AX_12, math.radians(60), 0.0, -1, 307),
])
def test_hand_worked_ticks(table: ControlTable, q: float, offset: float, direction: int,
                           ticks: int) -> None:
    assert rad_to_ticks(q, table, offset, direction) == ticks


def test_angle_outside_the_servo_range_is_refused() -> None:
    with pytest.raises(ValueError, match=r"1024 ticks on the AX-12, outside its range \[0, 1023\]"):
        rad_to_ticks(math.radians(150), AX_12)


@given(tables, st.data(), offsets, directions)
def test_ticks_rad_ticks_round_trip(table: ControlTable, data: st.DataObject, offset: float,
                                    direction: int) -> None:
    ticks = data.draw(st.integers(table.min_tick, table.max_tick))
    q = ticks_to_rad(ticks, table, offset, direction)
    assert rad_to_ticks(q, table, offset, direction) == ticks


@given(tables, st.floats(-0.49, 0.49), offsets, directions, st.data())
def test_rad_ticks_rad_within_half_a_tick(table: ControlTable, frac: float, offset: float,
                                          direction: int, data: st.DataObject) -> None:
    ticks = data.draw(st.integers(table.min_tick + 1, table.max_tick - 1))
    q = ticks_to_rad(ticks, table, offset, direction) + frac * table.rad_per_tick
    back = ticks_to_rad(rad_to_ticks(q, table, offset, direction), table, offset, direction)
    assert abs(back - q) <= 0.5 * table.rad_per_tick + 1e-12


def test_hand_worked_speed_units() -> None:
    # 1 rad/s = 9.549 rpm: 83.8 units of 0.114 rpm, 41.7 units of 0.229 rpm
    assert rad_s_to_speed_units(1.0, MX_28) == 84
    assert rad_s_to_speed_units(1.0, XM430_W350) == 42
    assert rad_s_to_speed_units(6.0, AX_12) == 516
    # never 0, which means "no speed control" on these servos; clamped at the top
    assert rad_s_to_speed_units(1e-6, MX_28) == 1
    assert rad_s_to_speed_units(100.0, XM430_W350) == 200
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="speed"):
            rad_s_to_speed_units(bad, MX_28)


@given(tables, st.data())
def test_speed_units_round_trip(table: ControlTable, data: st.DataObject) -> None:
    units = data.draw(st.integers(1, table.max_speed_units))
    assert rad_s_to_speed_units(speed_units_to_rad_s(units, table), table) == units


@given(tables, st.data(), directions)
def test_present_speed_round_trip(table: ControlTable, data: st.DataObject,
                                  direction: int) -> None:
    units = data.draw(st.integers(-1023, 1023))
    v = units * table.rad_s_per_speed_unit
    raw = encode_present_speed(v, table, direction)
    assert decode_present_speed(raw, table, direction) == pytest.approx(v, abs=1e-12)


def test_hand_worked_present_values() -> None:
    # 1.0: bit 10 = clockwise = negative; 2.0: two's complement
    assert decode_present_speed(0x400 | 100, MX_28) == pytest.approx(-100 * 0.114 * math.pi / 30)
    assert decode_present_speed(0xFFFFFFFF, XM430_W350) == pytest.approx(-0.229 * math.pi / 30)
    assert decode_present_speed(100, MX_28, direction=-1) < 0
    assert decode_load(0x400 | 100, MX_28) == pytest.approx(-0.1)
    assert decode_load(500, AX_12) == pytest.approx(0.5)
    assert decode_load(0xFFFF, XM430_W350) == pytest.approx(-1 / 1193)
    assert decode_current_a(100, XM430_W350) == pytest.approx(0.269)
    assert decode_current_a(100, MX_28) is None
    assert decode_voltage(123) == pytest.approx(12.3)
    assert decode_temperature(41) == 41.0


def test_error_names() -> None:
    assert decode_status_error(0x24, 1.0) == ("overheating", "overload")
    assert decode_status_error(0x01, 1.0) == ("input_voltage",)
    assert decode_status_error(0x80 | 3, 2.0) == ("crc", "alert")
    assert decode_status_error(0, 2.0) == ()
    assert decode_hardware_error(0x21) == ("input_voltage", "overload")
    assert decode_hardware_error(0x04) == ("overheating",)
