"""Health and the stops (issue 18 item 12): a stop is always open — ``POST /v1/base/stop`` as
``POST /v1/stop`` — and health reports a real-time loop that runs late as ``degraded``."""

from __future__ import annotations

import time

import httpx

from protocol.settings import Settings
from server.controller import DEGRADED_MIN_TICKS, DEGRADED_P99_PERIODS
from tests.server.conftest import Avatar, run_avatar

TOKEN = "s3cret-token"
RIGHT = {"Authorization": f"Bearer {TOKEN}"}


def test_the_base_stop_is_open_like_the_arm_stop(fast_settings: Settings) -> None:
    assert fast_settings.base is not None
    with run_avatar(fast_settings, token=TOKEN) as url, \
            httpx.Client(base_url=url + "/v1") as c:
        assert c.put("/base/velocity", json={"velocity_m_s": 0.1}).status_code == 401
        r = c.put("/base/velocity", json={"velocity_m_s": 0.1}, headers=RIGHT)
        assert r.status_code == 202, r.text
        r = c.post("/base/stop")  # no token: anyone who sees the robot may stop it
        assert r.status_code == 200, r.text
        assert r.json()["commanded_m_s"] == 0.0
        assert c.post("/stop").status_code == 200
        assert c.delete("/stop").status_code == 401  # releasing a stop is a command


def test_a_late_real_time_loop_is_reported_degraded(realtime_avatar: Avatar) -> None:
    """Ticks stalled 80 ms each (as a render on the control thread did) push the p99 of the
    periods past the bound: health says ``degraded``, and still reports no fault."""
    controller = realtime_avatar.controller()
    dt = controller.dt_s
    with httpx.Client(base_url=realtime_avatar + "/v1") as c:
        deadline = time.monotonic() + 20
        while c.get("/health").json()["control_steps"] < DEGRADED_MIN_TICKS:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        for _ in range(20):
            controller.call(lambda _backend: time.sleep(0.08)).result(timeout=5)
        health = c.get("/health").json()
        assert health["control_period_p99_s"] > DEGRADED_P99_PERIODS * dt
        assert health["status"] == "degraded", health
        assert health["faults"] == {}
        # a fault outranks a late loop; the stop does too
        assert c.post("/stop").status_code == 200
        assert c.get("/health").json()["status"] == "stopped"


def test_a_late_real_time_loop_never_runs_its_clock_ahead(realtime_avatar: Avatar) -> None:
    """After a stall the loop does not catch up with ticks back to back: the control clock
    never advances faster than the wall clock (else a real arm or base runs faster than
    commanded: a 0.5 s base command stopped after 0.3 s of the Pioneer's time)."""
    controller = realtime_avatar.controller()
    loop, dt = controller.loop, controller.dt_s
    for _ in range(3):
        controller.call(lambda _backend: time.sleep(0.2)).result(timeout=5)  # within 0.25 s
        wall0, t0 = time.perf_counter(), loop.t_s
        time.sleep(0.3)
        wall1, t1 = time.perf_counter(), loop.t_s
        # (before the fix: 0.3 s of wall time, 0.5 s of control time)
        assert t1 - t0 <= (wall1 - wall0) + 2 * dt, (t1 - t0, wall1 - wall0)
