"""Fixtures of the brain's tests: example scenarios on small lattices with their occupancy.

Until the rasterised occupancy (``brain.handspace``) lands, the occupancy here is the sampled
stand-in of ``tests/brain/naive.py``: exact contact classes per cell at sampled times.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from brain import gcm
from brain.lattice import Lattice, Occupancy
from protocol.kinematics import Limb
from protocol.scenario import Scenario, load_scenario
from tests.brain import naive
from tests.conftest import CONFIG

SMALL_R = 12
SMALL_K = 12


@dataclass(frozen=True)
class World:
    """A scenario on a lattice, with its occupancy and λ0."""

    scenario: Scenario
    limb: Limb
    lattice: Lattice
    occupancy: Occupancy
    start: tuple[int, int, int]


def make_world(name: str, r: int = SMALL_R, k: int = SMALL_K) -> World:
    scenario = load_scenario(CONFIG / "scenarios" / f"{name}.yaml")
    limb = scenario.limb_model()
    lattice = Lattice(limb, r=r, k=k)
    occupancy = naive.sampled_occupancy(scenario, lattice)
    hand, alpha = gcm.scenario_start(scenario, limb)
    return World(scenario, limb, lattice, occupancy, gcm.start_cell_of(lattice, hand, alpha))


_WORLDS: dict[tuple[str, int, int], World] = {}


def world(name: str, r: int = SMALL_R, k: int = SMALL_K) -> World:
    """The example scenario ``name`` on an (r, K) lattice, built once per session."""
    key = (name, r, k)
    if key not in _WORLDS:
        _WORLDS[key] = make_world(name, r, k)
    return _WORLDS[key]


@pytest.fixture(scope="session")
def parry_world() -> World:
    return world("parry-riposte")


@pytest.fixture(scope="session")
def target_world() -> World:
    return world("static-target")
