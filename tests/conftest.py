"""Fixtures shared by the whole suite."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
    """config/virtual.toml, with the control loop a thread of the server
    (``avatar.control_process = false``): the tests' in-process servers look into their
    controller (``Avatar.controller()``), and a thread starts in half the time. The process
    that the file ships has tests of its own (tests/server/test_control_process.py runs the
    threaded tests' bodies over it), and every test that starts ``avatar-server`` on the file
    runs it."""
    return with_avatar(load_settings(CONFIG / "virtual.toml"), control_process=False)


def with_avatar(settings: Settings, **avatar: Any) -> Settings:
    """The settings with some ``[avatar]`` keys replaced (e.g. ``realtime=False``)."""
    return settings.model_copy(update={"avatar": settings.avatar.model_copy(update=avatar)})


@pytest.fixture(scope="session")
def poppy_settings() -> Settings:
    return load_settings(CONFIG / "poppy-torso.toml")


@pytest.fixture(scope="session")
def paper_limb(virtual_settings: Settings) -> Limb:
    """The paper's simulation geometry: ρ = 1, h = 3, forearm 0.15 m."""
    return virtual_settings.limb_model()
