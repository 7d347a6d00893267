"""Fitness (eqs 22–25) on tiny maps worked out by hand, attributes and motivations."""

from __future__ import annotations

import numpy as np
import pytest

from brain.fitness import PRESETS, Motivation, fitness, parse_motivation

# Three parries. λ1 = 0: ripostes at 0.2 s and 0.4 s with L 0.5 and 1.0;
# λ1 = 1: one riposte at 0.8 s with L 0.2; λ1 = 2: none (empty A2).
TIMES = [np.array([0.4, 0.2]), np.array([0.8]), np.array([])]
LETHAL = [np.array([0.5, 1.0]), np.array([0.2]), np.array([])]


def test_features_by_hand() -> None:
    f = fitness(TIMES, LETHAL)
    # T = (0.2, 0.8, -), max T = 0.8: F_imm = 1 − T/0.8
    np.testing.assert_allclose(f.imminence, [0.75, 0.0, 0.0])
    np.testing.assert_allclose(f.lethality, [0.75, 0.2, 0.0])
    np.testing.assert_allclose(f.versatility, [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(f.n_attacks, [2, 1, 0])
    assert np.isnan(f.riposte_time[2])
    assert f.attributes() == ["ILV", "V", ""]
    assert f.attributes(threshold=0.8) == ["V", "", ""]


def test_compound_eq25_and_presets() -> None:
    f = fitness(TIMES, LETHAL)
    np.testing.assert_allclose(f.compound(PRESETS["opening"]), [1.75, 0.5, 0.0])
    np.testing.assert_allclose(f.compound(PRESETS["closing"]), [1.5, 0.2, 0.0])
    np.testing.assert_allclose(f.compound(Motivation(0, 1, 0)), [0.75, 0.2, 0.0])


def test_whole_chain_imminence() -> None:
    # parries at 0.5 s and 0.1 s: chain times 0.7 and 0.9, max 0.9
    f = fitness(TIMES[:2], LETHAL[:2], parry_times=np.array([0.5, 0.1]))
    np.testing.assert_allclose(f.imminence, [1 - 0.7 / 0.9, 0.0])


def test_all_empty_scores_zero() -> None:
    f = fitness([np.array([]), np.array([])], [np.array([]), np.array([])])
    assert not f.features().any()
    assert f.attributes() == ["", ""]


def test_parse_motivation() -> None:
    assert parse_motivation("imm=1,let=0,ver=1") == Motivation(1, 0, 1)
    assert parse_motivation("let=2") == Motivation(0, 2, 0)
    assert parse_motivation("closing") == PRESETS["closing"]
    with pytest.raises(ValueError, match="'speed=1' is not imm=W"):
        parse_motivation("speed=1")
    with pytest.raises(ValueError, match="imm: 'fast' is not a number"):
        parse_motivation("imm=fast")
    with pytest.raises(ValueError, match="not all 0"):
        parse_motivation("imm=0")
