"""Against real servos: set ``AVATAR_DXL_SETTINGS`` to a robot-mode settings file whose bus
is connected (e.g. ``config/poppy-torso.toml``). Read-only: nothing moves, torque untouched."""

from __future__ import annotations

import os

import pytest

from protocol.settings import load_settings
from server.backends.dynamixel.bus import DynamixelBus

SETTINGS = os.environ.get("AVATAR_DXL_SETTINGS")

pytestmark = [
    pytest.mark.hardware,
    pytest.mark.skipif(not SETTINGS, reason="no real servo bus: set AVATAR_DXL_SETTINGS to a "
                                            "robot-mode settings file to run"),
]


def test_real_servos_answer_and_read_within_limits() -> None:
    assert SETTINGS is not None
    settings = load_settings(SETTINGS)
    with DynamixelBus(settings) as bus:
        state = bus.read_state()
    for name, j in settings.joints.items():
        s = state[name]
        assert s.fault is None, s.fault
        assert s.position_rad is not None
        lo, hi = j.limits_rad
        # a joint resting slightly outside its software limits is a calibration problem
        assert lo - 0.2 <= s.position_rad <= hi + 0.2, (name, s.position_rad, (lo, hi))
        assert s.voltage_v is not None and 6.0 <= s.voltage_v <= 16.0
