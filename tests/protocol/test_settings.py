"""Settings files: the shipped ones load; each kind of mistake gets its own clear message."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from protocol.errors import SettingsError
from protocol.settings import DEFAULT_SETTINGS, load_settings, resolve_settings_path
from tests.conftest import CONFIG

VIRTUAL = (CONFIG / "virtual.toml").read_text()


def test_virtual_settings_are_the_papers_simulation_geometry() -> None:
    s = load_settings(CONFIG / "virtual.toml")
    limb = s.limb_model()
    assert s.avatar.mode == "virtual"
    assert limb.forearm == 0.15
    assert limb.rho == pytest.approx(1.0) and limb.h == pytest.approx(3.0)


def test_poppy_settings_are_the_papers_robot() -> None:
    s = load_settings(CONFIG / "poppy-torso.toml")
    assert s.avatar.mode == "robot"
    assert (s.limb.upper_arm_m, s.limb.forearm_m, s.limb.foil_m) == (0.155, 0.15, 0.45)
    assert s.bus is not None and s.bus.baud_rate == 1_000_000 and s.bus.protocol == 1.0
    servos = {name: j.servo for name, j in s.joints.items()}
    assert all(servo is not None for servo in servos.values())
    assert servos["elbow"].direction == -1  # type: ignore[union-attr]
    assert servos["elbow"].zero_offset_rad == pytest.approx(math.pi)  # type: ignore[union-attr]


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def _error(path: Path) -> str:
    with pytest.raises(SettingsError) as info:
        load_settings(path)
    return str(info.value)


def test_missing_key(tmp_path: Path) -> None:
    p = _write(tmp_path, VIRTUAL.replace("forearm_m = 0.15\n", ""))
    assert _error(p) == f"{p}: limb.forearm_m: missing required key"


def test_wrong_type(tmp_path: Path) -> None:
    p = _write(tmp_path, VIRTUAL.replace("forearm_m = 0.15", 'forearm_m = "long"'))
    msg = _error(p)
    assert msg.startswith(f"{p}: limb.forearm_m: ")
    assert "valid number" in msg and "'long'" in msg


def test_negative_length(tmp_path: Path) -> None:
    p = _write(tmp_path, VIRTUAL.replace("foil_m = 0.45", "foil_m = -0.45"))
    assert _error(p) == f"{p}: limb.foil_m: Input should be greater than 0 (got -0.45)"


def test_reversed_limit(tmp_path: Path) -> None:
    p = _write(tmp_path, VIRTUAL.replace("limits_rad = [0.5236, 3.14159]",
                                         "limits_rad = [3.14159, 0.5236]"))
    assert _error(p) == (f"{p}: joints.elbow: limits_rad: lower limit 3.14159 must be below "
                         "upper limit 0.5236")


def test_unknown_key_is_a_typo(tmp_path: Path) -> None:
    p = _write(tmp_path, VIRTUAL.replace("foil_m = 0.45", "foil_m = 0.45\nfoil_lenght = 1"))
    assert _error(p) == f"{p}: limb.foil_lenght: unknown key (check its spelling)"


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    p = _write(tmp_path, "[limb\nforearm_m = 0.15")
    assert _error(p).startswith(f"{p}: not valid TOML: ")
    assert _error(tmp_path / "nope.toml") == f"{tmp_path / 'nope.toml'}: no such settings file"


def test_robot_mode_requires_a_bus(tmp_path: Path) -> None:
    text = (CONFIG / "poppy-torso.toml").read_text()
    start = text.index("[bus]")
    end = text.index("[server]")
    p = _write(tmp_path, text[:start] + text[end:])
    assert _error(p) == f"{p}: (top level): bus: a [bus] table is required in robot mode"


def test_elbow_limits_must_be_interior_angles(tmp_path: Path) -> None:
    p = _write(tmp_path, VIRTUAL.replace("limits_rad = [0.5236, 3.14159]",
                                         "limits_rad = [-0.5, 3.14159]"))
    assert "joints: elbow.limits_rad: [-0.5, 3.14159] must lie within [0, π]" in _error(p)


def test_precedence_option_then_environment_then_default(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("AVATAR_SETTINGS", raising=False)
    assert resolve_settings_path(None) == DEFAULT_SETTINGS
    assert DEFAULT_SETTINGS == CONFIG / "virtual.toml"
    monkeypatch.setenv("AVATAR_SETTINGS", str(tmp_path / "env.toml"))
    assert resolve_settings_path(None) == tmp_path / "env.toml"
    assert resolve_settings_path("cli.toml") == Path("cli.toml")


def test_a_real_arm_or_base_needs_the_wall_clock(tmp_path: Path) -> None:
    """``realtime = false`` runs the control clock as fast as the computer can: allowed in a
    simulation, refused for real servos and for a real base (issue 18: durations of 0.5 s of
    control time lasted 0.3 s of the Pioneer's)."""
    robot = (CONFIG / "poppy-torso.toml").read_text().replace("realtime = true",
                                                               "realtime = false")
    p = _write(tmp_path, robot)
    assert _error(p) == (f"{p}: (top level): avatar.realtime: robot mode needs realtime = true "
                         "(with false the clock runs faster than the wall clock, and the "
                         "servos with it)")
    virtual_arm_real_base = VIRTUAL.replace("realtime = true", "realtime = false").replace(
        'mode = "virtual"\n', 'mode = "pioneer"\nport = "/dev/ttyUSB1"\n')
    assert virtual_arm_real_base.count('mode = "pioneer"') == 1
    p = _write(tmp_path, virtual_arm_real_base)
    assert "avatar.realtime: a pioneer base needs realtime = true" in _error(p)
    load_settings(_write(tmp_path, VIRTUAL.replace("realtime = true", "realtime = false")))
