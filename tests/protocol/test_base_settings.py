"""The ``[base]`` table of the settings (issue 10)."""

from __future__ import annotations

import tomllib

import pytest

from protocol.errors import SettingsError
from protocol.settings import load_settings, parse_settings
from tests.conftest import CONFIG


def data(**base: object) -> dict:
    d = tomllib.loads((CONFIG / "virtual.toml").read_text(encoding="utf-8"))
    d["base"] = {"mode": "virtual", **base}
    return d


def test_the_example_files_describe_their_bases() -> None:
    virtual = load_settings(CONFIG / "virtual.toml").base
    assert virtual is not None and virtual.mode == "virtual" and virtual.limits_m == (-1, 1)
    pioneer = load_settings(CONFIG / "poppy-torso.toml").base
    assert pioneer is not None and pioneer.mode == "pioneer"
    assert pioneer.port == "/dev/ttyUSB1" and pioneer.baud_rate == 9600


def test_a_file_without_base_still_loads() -> None:
    d = data()
    del d["base"]
    assert parse_settings(d).base is None


@pytest.mark.parametrize(("base", "message"), [
    ({"limits_m": [0.2, 1.0]}, "base: limits_m: [0.2, 1.0] must contain the start position 0"),
    ({"mode": "pioneer"}, "base: port: a pioneer base needs its serial port"),
    ({"max_speed_m_s": 0}, "base.max_speed_m_s: Input should be greater than 0"),
    ({"mode": "roomba"}, "base.mode: Input should be 'virtual' or 'pioneer'"),
])
def test_bad_base_tables_name_the_key_and_the_reason(base: dict, message: str) -> None:
    with pytest.raises(SettingsError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_settings(data(**base), "virtual.toml")
