"""Fixtures shared by the whole suite."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from protocol.kinematics import Limb
from protocol.settings import Settings, load_settings

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"

settings.register_profile(
    "default", deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.load_profile("default")


@pytest.fixture(scope="session")
def virtual_settings() -> Settings:
    return load_settings(CONFIG / "virtual.toml")


@pytest.fixture(scope="session")
def poppy_settings() -> Settings:
    return load_settings(CONFIG / "poppy-torso.toml")


@pytest.fixture(scope="session")
def paper_limb(virtual_settings: Settings) -> Limb:
    """The paper's simulation geometry: ρ = 1, h = 3, forearm 0.15 m."""
    return virtual_settings.limb_model()
