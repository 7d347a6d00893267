"""The Avatar's live page in a real browser: Debian's Chromium, headless, driven by Playwright.

The scene draws; telemetry updates while a trajectory runs; a slider moves its joint; the stop
button halts motion; a screenshot shows the limb (not a blank canvas).
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from protocol.scenario import load_scenario
from protocol.settings import Settings
from tests.conftest import CONFIG
from tests.server.conftest import Avatar, run_avatar

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# flags for a closed network and a root user (see the README's testing notes)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed (make test installs it with apt-get "
                    "where it can)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


@pytest.fixture
def avatar(virtual_settings: Settings) -> Iterator[Avatar]:
    with run_avatar(virtual_settings) as url:  # real time, as a person sees it
        with httpx.Client(base_url=url + "/v1", timeout=10) as c:
            # the scenario's start pose, then its scene
            pose = c.post("/arm/pose", json={"hand_m": [0.2389, -0.0816], "alpha_rad": 0.59,
                                             "duration_s": 0.3}).json()
            _wait(c, pose["id"])
            scenario = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
            assert c.put("/scene", json=scenario.model_dump(mode="json")).status_code == 200
        yield url


def _wait(c: httpx.Client, traj_id: str, timeout_s: float = 20) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while (st := c.get(f"/arm/trajectories/{traj_id}").json())["state"] == "running":
        assert time.monotonic() < deadline
        time.sleep(0.02)
    return st


def _inked_pixels(page: Any) -> dict[str, int]:
    """Pixels of the canvas by colour class: dark (the arm), pink (the body)."""
    counts: dict[str, int] = page.evaluate("""() => {
        const c = document.getElementById('plane');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let dark = 0, pink = 0;
        for (let i = 0; i < d.length; i += 4) {
            if (d[i + 3] < 10) continue;
            if (d[i] < 60 && d[i + 1] < 60 && d[i + 2] < 60) dark++;
            else if (d[i] > 200 && d[i + 1] < 200 && d[i + 2] > 150) pink++;
        }
        return {dark, pink};
    }""")
    return counts


def test_page_draws_the_scene_and_follows_telemetry(browser: Any, avatar: Avatar,
                                                    tmp_path: Path) -> None:
    page = browser.new_page()
    page.goto(avatar + "/")
    page.wait_for_selector("#link.on", timeout=15_000)
    page.wait_for_function("document.querySelectorAll('#joints tbody tr').length === 3")
    page.wait_for_function("() => true", polling=500)  # a few frames drawn
    time.sleep(0.5)
    ink = _inked_pixels(page)
    assert ink["dark"] > 300, ink  # the limb
    assert ink["pink"] > 2000, ink  # the opponent's body
    shot = tmp_path / "page.png"
    page.locator("#plane").screenshot(path=str(shot))
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("L"))
    assert pixels.std() > 10 and (pixels < 60).sum() > 300  # not blank: the limb is drawn

    # telemetry updates while a trajectory runs
    shoulder = page.locator('#joints tr[data-joint="shoulder"] .pos')
    before = float(shoulder.inner_text())
    with httpx.Client(base_url=avatar + "/v1", timeout=10) as c:
        st = c.post("/arm/trajectories", json={"space": "joint", "points": [
            {"t_s": 0.8, "joints_rad": {"shoulder": -0.5, "elbow": 2.0, "wrist": 0.59}}]}).json()
        seen = set()
        while c.get(f"/arm/trajectories/{st['id']}").json()["state"] == "running":
            seen.add(float(shoulder.inner_text()))
            time.sleep(0.05)
    assert len(seen) >= 5  # the readout moved through intermediate values
    page.wait_for_function("Math.abs(Number(document.querySelector("
                           "'#joints tr[data-joint=\"shoulder\"] .pos').textContent) + 0.5) "
                           "< 0.01", timeout=5_000)
    assert before == pytest.approx(-0.9, abs=0.01)
    page.close()


def test_slider_moves_its_joint_and_stop_halts(browser: Any, avatar: Avatar) -> None:
    page = browser.new_page()
    page.goto(avatar + "/")
    page.wait_for_selector("#link.on", timeout=15_000)
    slider = page.locator('input[data-joint="wrist"]')
    slider.wait_for()
    assert slider.get_attribute("min") == "-1.5708" and slider.get_attribute("max") == "1.5708"
    slider.evaluate("(s) => { s.value = '0.1'; s.dispatchEvent(new Event('input'));"
                    " s.dispatchEvent(new Event('change')); }")
    with httpx.Client(base_url=avatar + "/v1", timeout=10) as c:
        deadline = time.monotonic() + 10
        while abs(c.get("/joints/wrist").json()["position_rad"] - 0.1) > 0.01:
            assert time.monotonic() < deadline, "the slider did not move the wrist"
            time.sleep(0.05)
        # a slow motion, stopped from the page
        st = c.post("/arm/trajectories", json={"space": "joint", "points": [
            {"t_s": 4.0, "joints_rad": {"shoulder": 0.6, "elbow": 2.0, "wrist": 0.1}}]}).json()
        time.sleep(0.5)
        page.click("#estop")
        page.wait_for_function("document.getElementById('command-status').textContent"
                               ".includes('emergency stop')", timeout=5_000)
        assert c.get(f"/arm/trajectories/{st['id']}").json()["state"] == "aborted"
        a = c.get("/joints/shoulder").json()["position_rad"]
        time.sleep(0.3)
        b = c.get("/joints/shoulder").json()["position_rad"]
        assert abs(b - a) < 0.01 and a < 0.3  # halted well short of the goal
        assert c.get("/health").json()["estopped"] is True
        page.click("#clear")
        page.wait_for_function("document.getElementById('command-status').textContent === ''")
        assert c.get("/health").json()["estopped"] is False
    page.close()
