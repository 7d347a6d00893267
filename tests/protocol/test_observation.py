"""The sensor model of a scenario (``observation``) and the observed opponent on the wire
(issue 16 part 1)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from protocol.errors import SettingsError
from protocol.messages import OpponentObservation, Telemetry
from protocol.scenario import ObservationSpec, load_scenario, parse_scenario, scene_at
from tests.conftest import CONFIG

SCENARIO = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")


def test_without_noise_the_sensor_reports_the_truth() -> None:
    state = scene_at(SCENARIO, 1.0)
    assert ObservationSpec().perturb(state) is state
    assert SCENARIO.observation == ObservationSpec()  # the shipped files: no noise


def test_the_noise_is_seeded_per_instant_and_has_the_stated_deviation() -> None:
    spec = ObservationSpec(noise_m=0.003, seed=7)
    state = scene_at(SCENARIO, 1.0)
    a, b = spec.perturb(state), spec.perturb(state)
    assert a.blade is not None and b.blade is not None and state.blade is not None
    assert np.array_equal(a.blade, b.blade) and a.body == b.body  # repeatable
    other = ObservationSpec(noise_m=0.003, seed=8).perturb(state)
    assert other.blade is not None and not np.array_equal(other.blade, a.blade)
    # over many instants: zero mean, the stated standard deviation, on body and blade
    errs = []
    for t in np.arange(0.6, 2.6, 0.001):
        truth = scene_at(SCENARIO, float(t))
        seen = spec.perturb(truth)
        assert seen.blade is not None and truth.blade is not None
        errs.append((seen.blade - truth.blade).ravel())
    e = np.concatenate(errs)
    assert abs(e.mean()) < 3 * 0.003 / np.sqrt(len(e))
    assert e.std() == pytest.approx(0.003, rel=0.03)


def test_a_noisy_body_box_keeps_its_order() -> None:
    spec = ObservationSpec(noise_m=0.5, seed=1)  # absurd noise: the order must survive it
    for t in np.arange(0.0, 2.0, 0.05):
        body = spec.perturb(scene_at(SCENARIO, float(t))).body
        assert body is not None and body[0] <= body[1] and body[2] <= body[3]


def test_a_negative_noise_is_refused_naming_the_field() -> None:
    data = SCENARIO.model_dump(mode="json")
    data["observation"] = {"noise_m": -0.01}
    with pytest.raises(SettingsError, match="observation.noise_m"):
        parse_scenario(data)


def test_an_observation_validates_its_box_and_blade() -> None:
    OpponentObservation(t_s=0.1, body_m=(0.7, 0.9, -1.4, 0.35), blade_m=[(0.6, 0.1)])
    with pytest.raises(ValidationError, match="body_m"):
        OpponentObservation(t_s=0.1, body_m=(0.9, 0.7, -1.4, 0.35))
    with pytest.raises(ValidationError, match="blade_m"):
        OpponentObservation(t_s=0.1, blade_m=[(0.0, 0.0)] * 3)
    with pytest.raises(ValidationError, match="t_s"):
        OpponentObservation(t_s=-1.0)
    with pytest.raises(ValidationError):
        OpponentObservation(t_s=float("nan"))


def test_telemetry_carries_an_observation_and_stays_compatible_without_one() -> None:
    base = {"t_s": 0.0, "wall_time_s": 0.0, "step": 0, "joints": [], "hand_m": (0.1, 0.0),
            "tip_m": (0.5, 0.0)}
    assert Telemetry.model_validate(base).opponent is None
    frame = Telemetry.model_validate({**base, "opponent": {"t_s": 0.5, "blade_m": [[0, 0],
                                                                                    [1, 1]]}})
    assert frame.opponent is not None and frame.opponent.blade_m == [(0, 0), (1, 1)]
