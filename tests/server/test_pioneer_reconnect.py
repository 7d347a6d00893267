"""The Pioneer keeps its odometry over reconnections (issue 18, item 13).

After a replug the driver took "the next SIP is the new zero" and cleared the fault at once,
so that a move commanded before that first SIP was never counted: +50.0 mm travelled, +48.0
counted; 245 vs 250 mm after 4 reconnections, and once the loss reached ``MOVE_DONE_M`` the
base reported ``moving: true`` for ever at rest. Now the base stays faulted (refuses motion)
until the first SIP after the handshake, and the position carries across.

The emulator's first SIP comes 0.1 s after OPEN, as a real robot's free-running SIP clock may;
the client commands the move the moment the API lets it."""

from __future__ import annotations

import time
from collections.abc import Iterator

import httpx
import pytest

from tests.server.pioneer_emulator import PioneerEmulator
from tests.server.test_base_pioneer import client, robot, wait_for

__all__ = ["client", "robot"]  # the fixtures, over the emulator below

STEP_M = 0.05


@pytest.fixture
def pioneer() -> Iterator[PioneerEmulator]:
    with PioneerEmulator(first_sip_delay_s=0.1) as emu:
        yield emu


def at_rest(client: httpx.Client, pioneer: PioneerEmulator) -> bool:
    with pioneer.lock:
        still = pioneer.goal_mm is None and pioneer.v_mm_s == 0.0
    base = client.get("/base").json()
    return still and not base["moving"] and base["velocity_m_s"] == 0.0


def move_as_soon_as_allowed(client: httpx.Client) -> None:
    """POST the move until it is accepted (503 while the base is faulted)."""
    deadline = time.monotonic() + 10
    while True:
        r = client.post("/base/move", json={"distance_m": STEP_M})
        if r.status_code == 202:
            return
        assert r.status_code == 503, r.text
        assert time.monotonic() < deadline, r.text
        time.sleep(0.002)


@pytest.mark.slow
def test_travel_across_replugs_is_counted_in_full(client: httpx.Client,
                                                  pioneer: PioneerEmulator) -> None:
    assert client.get("/base").json()["fault"] is None  # ready when the server serves
    for n in range(1, 5):
        pioneer.unplug()
        wait_for(lambda: client.get("/base").json()["fault"] is not None, what="the fault")
        pioneer.replug()
        move_as_soon_as_allowed(client)
        wait_for(lambda: at_rest(client, pioneer), timeout_s=10, what="the end of the move")
        base = client.get("/base").json()
        # the robot's own odometry is the truth; the SIP carries it in whole mm
        assert pioneer.x_mm == pytest.approx(n * STEP_M * 1000, abs=1.0)
        assert base["position_m"] * 1000 == pytest.approx(pioneer.x_mm, abs=1.0), (n, base)
        assert base["moving"] is False and base["fault"] is None
