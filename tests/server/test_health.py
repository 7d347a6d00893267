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
