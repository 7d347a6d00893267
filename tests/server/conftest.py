"""Fixtures of the server tests: a Dynamixel bus emulated on a pseudo-terminal."""

from __future__ import annotations

import tomllib
from collections.abc import Iterator
from typing import Any

import pytest

from protocol.settings import Settings, parse_settings
from server.backends.dynamixel.bus import DynamixelBus
from server.backends.dynamixel.control_tables import control_table, rad_to_ticks
from tests.conftest import CONFIG
from tests.server.dxl_emulator import DxlBusEmulator

# Short enough for quick fault tests, long enough for a loaded two-core machine.
TEST_TIMEOUT_MS = 25.0


def dxl_settings_for(protocol: float, port: str = "/dev/null", **bus: Any) -> Settings:
    """poppy-torso.toml on the given port; on protocol 2.0 every servo an XM430-W350."""
    data = tomllib.loads((CONFIG / "poppy-torso.toml").read_text(encoding="utf-8"))
    data["bus"].update(port=port, protocol=protocol, timeout_ms=TEST_TIMEOUT_MS, retries=1)
    data["bus"].update(bus)
    if protocol == 2.0:
        for joint in data["joints"].values():
            joint["servo"]["model"] = "XM430-W350"
    return parse_settings(data, "poppy-torso.toml (test)")


def emulator_for(settings: Settings) -> DxlBusEmulator:
    """An emulator with the settings' servos, each at its joint's home position."""
    assert settings.bus is not None
    servos, ticks = {}, {}
    for (_, j), home in zip(settings.joints.items(), settings.home(), strict=True):
        assert j.servo is not None
        servos[j.servo.id] = j.servo.model
        ticks[j.servo.id] = rad_to_ticks(home, control_table(j.servo.model),
                                         j.servo.zero_offset_rad, j.servo.direction)
    return DxlBusEmulator(settings.bus.protocol, servos, ticks)


@pytest.fixture(params=[1.0, 2.0], ids=["protocol1", "protocol2"])
def dxl_protocol(request: pytest.FixtureRequest) -> float:
    """Protocol 1.0: MX-28, MX-28, AX-12 as poppy-torso.toml; 2.0: three XM430-W350."""
    value: float = request.param
    return value


@pytest.fixture
def dxl_emulator(dxl_protocol: float) -> Iterator[DxlBusEmulator]:
    emu = emulator_for(dxl_settings_for(dxl_protocol))
    yield emu
    emu.close()


@pytest.fixture
def dxl_settings(dxl_protocol: float, dxl_emulator: DxlBusEmulator) -> Settings:
    return dxl_settings_for(dxl_protocol, dxl_emulator.port)


@pytest.fixture
def dxl_bus(dxl_settings: Settings) -> Iterator[DynamixelBus]:
    """An opened :class:`DynamixelBus` over the real SDK, talking to ``dxl_emulator``."""
    bus = DynamixelBus(dxl_settings, reconnect_interval_s=0.05)
    bus.open()
    yield bus
    bus.close()
