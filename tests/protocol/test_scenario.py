"""Scenario files: the examples load, the script plays as written, mistakes name the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from protocol.errors import SettingsError
from protocol.scenario import BladePass, blade_passes, load_scenario, scene_at
from tests.conftest import CONFIG

SCENARIOS = sorted((CONFIG / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_example_loads_with_an_inline_limb(path: Path) -> None:
    s = load_scenario(path)
    assert s.limb.settings is None and s.limb.forearm_m == 0.15
    assert s.limb_model().rho == pytest.approx(1.0)


def test_json_and_yaml_are_the_same_scenario(tmp_path: Path) -> None:
    src = CONFIG / "scenarios" / "parry-riposte.yaml"
    data = yaml.safe_load(src.read_text())
    data["limb"] = {"settings": str(CONFIG / "virtual.toml")}
    p = tmp_path / "pr.json"
    p.write_text(json.dumps(data))
    assert load_scenario(p) == load_scenario(src)


def test_parry_riposte_script_plays_as_written() -> None:
    s = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    assert scene_at(s, 0.5).blade is None  # before the window
    # the body steps forward 6 cm in 1 s
    assert scene_at(s, 0.5).body[0] == pytest.approx(0.74 - 0.03)  # type: ignore[index]
    # the blade swings about the opponent's hand at 0.6 rad/s from 0.6 s: at 1.6 s, 0.6 rad
    blade = scene_at(s, 1.6).blade
    assert blade is not None
    np.testing.assert_allclose(blade[0], [0.62, 0.15])
    rest = np.array([0.22 - 0.62, 0.45 - 0.15])
    c, sn = np.cos(0.6), np.sin(0.6)
    np.testing.assert_allclose(blade[1] - blade[0], [c * rest[0] - sn * rest[1],
                                                     sn * rest[0] + c * rest[1]], atol=1e-12)
    # parried at 1.6 s: the blade leaves at once and the body steps back 3 cm in 1 s
    after = scene_at(s, 2.7, parry_time=1.6)
    assert after.blade is None
    assert after.body[0] == pytest.approx(0.74 - 0.06 + 0.03)  # type: ignore[index]
    assert s.max_object_speed() == pytest.approx(0.6 * 0.5)


def test_renewed_attacks_replay_the_blade_after_each_parry() -> None:
    s = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    r = s.model_copy(update={"after_parry": s.after_parry.model_copy(
        update={"renewal_s": 0.4})})
    # without renewals the blade is gone for good after the first parry
    assert blade_passes(s, [1.0, 2.0]) == [BladePass(0.6, 1.0, 0.0)]
    # with them, each parry ends a pass and starts the script again 0.4 s later
    passes = [(p.start_s, p.end_s, p.shift_s) for p in blade_passes(r, [1.0, 2.0])]
    np.testing.assert_allclose(passes, [(0.6, 1.0, 0.0), (1.4, 2.0, 0.8), (2.4, 4.4, 1.8)])
    assert blade_passes(r) == [BladePass(0.6, 2.6, 0.0)]
    assert scene_at(r, 1.2, [1.0]).blade is None
    # 0.2 s into the renewed pass the blade stands where it stood 0.2 s into the first
    np.testing.assert_allclose(scene_at(r, 1.6, [1.0]).blade, scene_at(r, 0.8).blade)
    # a parry that has not happened yet changes nothing
    np.testing.assert_allclose(scene_at(r, 1.6, [1.0, 2.0]).blade, scene_at(r, 0.8).blade)
    # the body stops its own script at the first parry and steps back 3 cm after each
    front = scene_at(r, 4.0, [1.0, 2.0]).body[0]  # type: ignore[index]
    assert front == pytest.approx(0.74 - 0.06 + 0.03 + 0.03)
    assert scene_at(r, 2.5, [1.0, 2.0]).body[0] == pytest.approx(  # type: ignore[index]
        0.74 - 0.06 + 0.03 + 0.015)
    # one instant is the same as a list of one
    one, listed = scene_at(s, 2.0, 1.6), scene_at(s, 2.0, [1.6])
    assert one.body == listed.body and one.blade is None and listed.blade is None


def test_a_renewal_must_come_after_the_blade_has_left(tmp_path: Path) -> None:
    msg = _bad(tmp_path, lambda d: d["after_parry"].update(blade_exit_s=0.3, renewal_s=0.2))
    assert "after_parry" in msg and "renewal_s" in msg and "after the blade has left" in msg


def _bad(tmp_path: Path, mutate: object) -> str:
    data = yaml.safe_load((CONFIG / "scenarios" / "parry-riposte.yaml").read_text())
    data["limb"] = {"settings": str(CONFIG / "virtual.toml")}
    mutate(data)  # type: ignore[operator]
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(SettingsError) as info:
        load_scenario(p)
    return str(info.value).removeprefix(f"{p}: ")


def test_malformed_scenarios_name_the_field(tmp_path: Path) -> None:
    def no_speeds(d: dict) -> None:  # type: ignore[type-arg]
        del d["speeds"]

    def reversed_window(d: dict) -> None:  # type: ignore[type-arg]
        d["objects"]["blade"]["window_s"] = [0.8, 0.2]

    def frames_back_in_time(d: dict) -> None:  # type: ignore[type-arg]
        d["objects"]["body"]["motion"]["frames"][1]["t_s"] = 0.0

    def negative_speed(d: dict) -> None:  # type: ignore[type-arg]
        d["speeds"]["hand_m_s"] = -1

    def unknown_motion(d: dict) -> None:  # type: ignore[type-arg]
        d["objects"]["blade"]["motion"]["kind"] = "spiral"

    assert _bad(tmp_path, no_speeds) == "speeds: missing required key"
    assert _bad(tmp_path, reversed_window) == (
        "objects.blade: window_s: the blade enters at 0.8 s and must leave after it, not at 0.2 s")
    assert _bad(tmp_path, frames_back_in_time) == (
        "objects.body.motion: frames[1].t_s: 0.0 s must be greater than frames[0].t_s = 0.0 s")
    assert _bad(tmp_path, negative_speed) == (
        "speeds.hand_m_s: Input should be greater than 0 (got -1)")
    assert _bad(tmp_path, unknown_motion).startswith("objects.blade.motion: Input tag 'spiral'")


def test_not_yaml_and_not_a_mapping(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("- just\n- a list\n")
    with pytest.raises(SettingsError, match="a scenario must be a mapping of keys, got list"):
        load_scenario(p)
    p.write_text("name: [unclosed\n")
    with pytest.raises(SettingsError, match="not valid YAML"):
        load_scenario(p)
