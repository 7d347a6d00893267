"""The Avatar's live page in a real browser: Debian's Chromium, headless, driven by Playwright.

The scene draws; telemetry updates while a trajectory runs; a slider moves its joint; the stop
button halts motion; a screenshot shows the limb (not a blank canvas). And a person fences the
brain from the page (issue 16 part 7): real ``avatar-server`` and ``brain fence`` processes, a
scripted drag of the puppet blade through the page's own pointer events, parried in PyBullet,
the decision latency shown.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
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
from tests.e2e.fence_process import brain_fence
from tests.e2e.test_end_to_end import _avatar_server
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



def test_play_the_opponent_keeps_its_instruction(browser: Any, avatar: Avatar) -> None:
    """After "play the opponent" the page says what to do, and keeps saying it while the blade
    is out of the plane. The page's first null pose, 20 ms after the start, used to replace it
    with "blade out of the plane": a person hardly saw it, and the person's bout below missed
    it now and then (its fixture waits for it: 3 setup errors in about 100 runs)."""
    page = browser.new_page()
    page.goto(avatar + "/")
    page.wait_for_selector("#link.on", timeout=15_000)
    page.click("#fence")
    page.wait_for_function("document.getElementById('puppet-status').textContent"
                           ".includes('you are the opponent')", timeout=10_000)
    with httpx.Client(base_url=avatar + "/v1", timeout=10) as c:
        # a few of the page's null poses have come (POSE_PERIOD_MS, HEARTBEAT_TICKS in app.js)
        time.sleep(0.6)
        scene = c.get("/scene").json()
    assert "you are the opponent" in page.locator("#puppet-status").inner_text()
    assert scene["puppet"] is True, scene
    page.close()

# ------------------------------------------------------------------ a person plays the opponent

TIP = (0.45, 0.05)  # where the drag starts: the puppet blade's point (it is level, app.js)
THRUST_M_S = 0.2
"""The drag: a level thrust at the subject's shoulder height + 5 cm, within the generator's
thrusts (brain/opponents.py: 0.15–0.5 m/s). At the shoulder's height (y = 0) the forearm,
rising to the parry, met the blade first in one run of three (the predicted speed 15 % low);
5 cm higher, the anytime planner's parry meets the true blade for a predicted speed 15 % off
either way (checked in-process); unparried, the blade passes 1.6 cm over the shoulder."""
FENCE_BUDGET_S = float(os.environ.get("PAGE_FENCE_BUDGET_S", "0.25"))
"""The brain's decision budget in this test, s: the issue's 250 ms (``PAGE_FENCE_BUDGET_S``
replaces it). Until 17 Dec 2026 it was 0.8 s: at 0.4 s the parry stage took 0.42–0.81 s at a
load of 4–6 (16 Dec) and the bout was late. Since the legs are verified by a compiled kernel
the parry stage takes 0.08–0.13 s here (load 2–3, the browser, the Avatar and the brain on two
cores). The longer budget also kept a re-plan from taking over before the parry (its take-over
point is a budget ahead of the stream). Measured on a quiet machine, 17 Dec 2026: the drag
parried before any touch in 43 of 45 runs at 0.25 s (20 of 20, then 23 of 25), 19 of 20 at
0.8 s; that evening in 54 of 54 at 0.25 s (load 1.5–4.1), and the outcome test became strict."""


def _drawing_area(page: Any) -> dict[str, float]:
    """The canvas's drawing area in the viewport's CSS pixels (inside its border)."""
    area: dict[str, float] = page.evaluate("""() => {
        const c = document.getElementById('plane'), r = c.getBoundingClientRect();
        return {x: r.left + c.clientLeft, y: r.top + c.clientTop, width: c.clientWidth,
                height: c.clientHeight};
    }""")
    return area


def _to_page(box: dict[str, float], point: tuple[float, float]) -> tuple[float, float]:
    """A point of P (m) in the viewport's CSS pixels, as app.js's toPx maps it (the canvas
    is 500 × 640 px, shown unscaled)."""
    x0, x1, y0, y1 = -0.45, 1.15, -1.5, 0.55
    s = min(box["width"] / (x1 - x0), box["height"] / (y1 - y0))
    return box["x"] + (point[0] - x0) * s, box["y"] + box["height"] - (point[1] - y0) * s


@pytest.fixture(scope="module")
def person_bout(browser: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One bout, run once for the two tests below: `brain fence` on guard; on the page, "play
    the opponent" loads the puppet scene and starts the bout; the test presses on the blade's
    tip and drags it level at the subject at 0.2 m/s with the browser's own pointer (CDP
    input events, as Playwright's mouse sends them, stamped with the instant of each
    position), the page posting poses at 50 Hz. What the brain reported, the Avatar's contact
    events and streams, and what the page showed at the bout's end (and the bout's figure)."""
    figures = tmp_path_factory.mktemp("fence")
    with _avatar_server() as url, brain_fence(
            url, "--bouts", "1", "--json", "--wait", "120", "--budget-s", str(FENCE_BUDGET_S),
            "--figures", str(figures)) as brain:
        # tall enough that the whole plane is in view, unscrolled
        page = browser.new_page(viewport={"width": 1280, "height": 1000})
        try:
            page.goto(url + "/")
            page.wait_for_selector("#link.on", timeout=15_000)
            assert brain.wait_watching(180), brain.err_tail()
            # the brain's board told the page it is on guard
            page.wait_for_function("document.getElementById('bout-phase').textContent"
                                   ".includes('watching')", timeout=10_000)
            page.click("#fence")
            try:
                page.wait_for_function("document.getElementById('puppet-status').textContent"
                                       ".includes('you are the opponent')", timeout=10_000)
            except Exception as err:  # Playwright's TimeoutError: say what the page said
                if type(err).__name__ != "TimeoutError":
                    raise
                said = {k: page.locator(k).inner_text() for k in (
                    "#puppet-status", "#command-status", "#bout-phase", "#bout-problems")}
                raise AssertionError("the page did not say 'you are the opponent' within 10 s "
                                     f"of the click: {said}; {brain.err_tail()}") from None
            time.sleep(1.0)  # the page's null poses teach the Avatar its clock
            box = _drawing_area(page)
            assert box["y"] >= 0 and box["y"] + box["height"] <= 1000, box  # all of it in view
            # the browser's own input pipeline over CDP (what Playwright's mouse uses), each
            # event stamped with the instant its position was computed for
            cdp = page.context.new_cdp_session(page)

            def mouse(kind: str, point: tuple[float, float], buttons: int, at: float) -> None:
                x, y = _to_page(box, point)
                cdp.send("Input.dispatchMouseEvent", {
                    "type": kind, "x": x, "y": y, "button": "left", "buttons": buttons,
                    "clickCount": 1 if kind != "mouseMoved" else 0, "timestamp": at})

            t0 = time.time()
            mouse("mousePressed", TIP, 1, t0)
            with httpx.Client(base_url=url + "/v1", timeout=10) as c:
                while (t := time.time() - t0) < 2.0:
                    mouse("mouseMoved", (TIP[0] - THRUST_M_S * t, TIP[1]), 1, t0 + t)
                    # ~30 Hz: the browser stamps each position, the Avatar plays them on that
                    # clock; faster, this loop would take the CPU the brain needs
                    time.sleep(0.03)
                mouse("mouseReleased", (TIP[0] - THRUST_M_S * t, TIP[1]), 0, time.time())
                line = brain.report_line()  # the bout ends at the puppet scene's horizon
                assert line, brain.err_tail()
                rep = json.loads(line)
                events = c.get("/events").json()
                # how many of the page's poses came too late for the Avatar's jitter buffer
                late = c.put("/scene/puppet", json={"blade_m": None}).json()["late"]
                # the streams that carried a point (a bout found late once its stream is
                # open ends it empty: nothing sent)
                streams = [t["id"] for t in c.get("/arm/trajectories").json()
                           if t["kind"] == "stream" and t["n_points"] > 0]
            print(f"\nperson's bout: {rep}\nevents: {events}\nposes late for the buffer: "
                  f"{late}", file=sys.stderr)
            assert rep["detected"], rep
            page.wait_for_function("document.getElementById('bout-phase').textContent"
                                   ".includes('bout over')", timeout=20_000)
            defences = sum(e["kind"] == "defence" for e in events)
            page.wait_for_function("document.querySelectorAll('#events .ev-defence').length "
                                   f">= {defences}", timeout=10_000)
            shown = {key: page.locator(sel).inner_text() for key, sel in (
                ("latency", "#latency"), ("phase", "#bout-phase"),
                ("predicted", "#bout-predicted"))}
            shown["defences"] = page.locator("#events .ev-defence").count()
            brain.proc.wait(timeout=30)
        finally:
            page.close()
    return {"report": rep, "events": events, "streams": streams, "shown": shown,
            "load": os.getloadavg()[0]}


@pytest.mark.slow
def test_a_person_fences_the_brain_from_the_page(person_bout: dict[str, Any]) -> None:
    """The path, strictly: the brain fenced the person's drag as any opponent (detected it,
    and streamed a parry by its deadline, or, too late, sent nothing and said so: part 6); the
    page showed the decision latency the brain reported (to the ms) against its budget, the
    predicted model, the bout's end, and every parry the Avatar reported. Without `brain
    fence` there is no report and this fails."""
    rep, shown = person_bout["report"], person_bout["shown"]
    assert rep["detected"], rep
    assert shown["latency"].endswith(f"ms (budget {1000 * FENCE_BUDGET_S:.0f} ms)"), shown
    assert abs(float(shown["latency"].split()[0]) - 1000 * rep["decision_latency_s"]) \
        <= 0.5 + 1e-6, shown
    assert shown["predicted"] == rep["predicted_kind"]
    assert "bout over" in shown["phase"] and f"bout {rep['bout']}" in shown["phase"], shown
    assert shown["defences"] == sum(e["kind"] == "defence" for e in person_bout["events"])
    if rep["late"]:  # past its deadline: nothing sent, and the bout says why
        assert not rep["streamed"] and not person_bout["streams"] and rep["problems"], rep
    else:
        assert rep["streamed"] and person_bout["streams"], rep
    # `brain fence` drew the bout (--figures)
    assert rep["figure"].endswith("bout-1.png") and Path(rep["figure"]).stat().st_size > 20_000


@pytest.mark.slow
def test_the_persons_drag_is_parried(person_bout: dict[str, Any]) -> None:
    """The outcome, in PyBullet: the brain's parry (the foil on the blade, while its stream
    moved the arm, not a blade run into a foil held still), before any touch on the subject;
    the figures printed. Strict since 17 Dec 2026: 54 of 54 runs parried, quiet machine
    (docs/live-fencing.md); an xfail before, at 43 of 45."""
    rep, events = person_bout["report"], person_bout["events"]
    print(f"\nload {person_bout['load']:.1f}; the person's bout: {rep}", file=sys.stderr)
    assert rep["streamed"] and not rep["late"], rep
    parries = [e for e in events if e["kind"] == "defence"]
    assert parries and parries[0]["link"] == "foil" and parries[0]["object"] == "blade", \
        (rep, events)
    assert parries[0]["trajectory_id"] == person_bout["streams"][-1], events
    assert rep["parry_s"] == pytest.approx(parries[0]["t_s"])
    hits = [e for e in events if e["kind"] == "hit"]
    assert not hits or hits[0]["t_s"] > parries[0]["t_s"], events  # parried first
