"""Fixtures of the brain's tests: example scenarios on small lattices with their occupancy.

The occupancy is the rasterised one of :func:`brain.handspace.occupancy`.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from brain import gcm
from brain.handspace import occupancy as rasterised
from brain.lattice import Lattice, Occupancy
from protocol.kinematics import Limb
from protocol.scenario import Scenario, load_scenario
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
    occupancy = rasterised(scenario, lattice)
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
    # at r = K = 12 the occupancy's inflation (tied to the cell size: a wrist step swings the
    # tip by 12 cm) closes an attack shell around λ0, whose tip is 2 cm from the body
    return world("parry-riposte", 24, 24)


@pytest.fixture(scope="session")
def target_world() -> World:
    return world("static-target", 24, 24)
