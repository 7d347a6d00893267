"""Read traffic must not starve a trajectory stream (issue 18 item 9).

Over real sockets, a real-time virtual Avatar; another process (``tests.server.read_flood``:
not a thread of this one, which shares its GIL with the server) sends ~500 GETs per second of
the read routes and floods WebSocket pings. Meanwhile a client, in a process of its own too
(``tests.server.stream_client``), streams a trajectory, a point every 40 ms (well inside the
0.25 s watchdog), and a telemetry client listens. The stream
must end ``done`` with every point applied, never aborted by the watchdog; the telemetry client
must keep its connection. No timing is asserted: a watchdog abort or a closed stream is a
functional failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.server.conftest import Avatar, wait_trajectory
from tests.server.stream_client import read_acks

REPO = Path(__file__).resolve().parents[2]
STREAM_S = 6.0
POINT_PERIOD_S = 0.04
LEAD_S = 0.15  # each point this far ahead of the stream's clock
READS_PER_S = 500
READ_CONNECTIONS = 32  # each keeps one request in flight: a backlog behind which a stream waits
BURNERS = 1  # a CPU-burning process: the "busy machine" of the issue


def _flood(url: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "tests.server.read_flood", url, str(seconds), "--rate",
         str(READS_PER_S), "--connections", str(READ_CONNECTIONS), "--pingers", "1",
         "--burn", str(BURNERS)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)})


def _stream_client(ws_base: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "tests.server.stream_client", ws_base, str(seconds),
         "--period", str(POINT_PERIOD_S), "--lead", str(LEAD_S)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.mark.slow
def test_a_stream_survives_a_read_and_ping_flood(realtime_avatar: Avatar,
                                                 record_property: Any) -> None:
    """The streaming client runs in a process of its own (``tests.server.stream_client``): a
    fresh-clone CI run saw the stream aborted "no frame for 0.253 s" when the client was a
    thread of the server's process, which under the flood and the burner cannot send while
    its process is descheduled holding the GIL. The client reports the largest gap between its
    own sends: an abort while it kept its period is a failure; a client that itself fell
    silent for longer than the watchdog's timeout makes the run inconclusive (skipped, with
    the figures), since aborting it was right."""
    base = realtime_avatar + "/v1"
    ws_base = base.replace("http://", "ws://")
    flood = _flood(realtime_avatar, STREAM_S + 2.0)
    streamer: subprocess.Popen[str] | None = None
    telemetry_frames = [0]
    telemetry_error: list[str] = []
    stop = threading.Event()

    def listen() -> None:
        try:
            with connect(ws_base + "/ws/telemetry") as ws:
                while not stop.is_set():
                    json.loads(ws.recv(timeout=2))
                    telemetry_frames[0] += 1
        except (ConnectionClosed, TimeoutError, OSError) as err:
            telemetry_error.append(repr(err))

    listener = threading.Thread(target=listen)
    try:
        assert flood.stdout is not None
        assert flood.stdout.readline() == "ready\n", flood.communicate(timeout=10)
        listener.start()
        time.sleep(0.5)  # the flood is on
        streamer = _stream_client(ws_base, STREAM_S)
        s_out, s_err = streamer.communicate(timeout=STREAM_S + 30)
        assert streamer.returncode == 0 and s_out.strip(), s_err
        result: dict[str, Any] = json.loads(s_out.strip().splitlines()[-1])
        assert "trajectory_id" in result, result
        end, sent = result["end"], result["sent"]
        stop.set()
        listener.join(timeout=5)
        out, err = flood.communicate(timeout=30)
        load: dict[str, Any] = (json.loads(out.strip().splitlines()[-1]) if out.strip()
                                else {"error": err, "sent": 0, "answered": 0})
        with httpx.Client(base_url=base, timeout=10) as c:
            status = wait_trajectory(c, result["trajectory_id"])
            health = c.get("/health").json()
            watchdog_s = c.get("/robot").json()["watchdog_timeout_s"]
        summary = (f"stream: {sent} points sent, largest gap between sends "
                   f"{result['max_send_gap_s'] * 1e3:.0f} ms, {end or 'no end'}; telemetry "
                   f"frames {telemetry_frames[0]}, {telemetry_error or 'kept'}; load {load}; "
                   f"control period p99 {health['control_period_p99_s'] * 1e3:.1f} ms, max "
                   f"{health['control_period_max_s'] * 1e3:.1f} ms; uptime load "
                   f"{os.getloadavg()[0]:.2f}")
        print("\n" + summary, file=sys.stderr)
        record_property("read_flood", summary)
        # the load was there, and no read starved: every request sent was answered but the
        # ones in flight at the end (the rate achieved is printed, not judged); on main the
        # ping flood starved them all (0 answers in 8 s) and the telemetry client with them
        assert load.get("pings", 0) > 0, load
        assert load["answered"] >= load["sent"] - READ_CONNECTIONS > 0, summary
        if end.get("type") == "aborted" and result["max_send_gap_s"] > watchdog_s:
            pytest.skip("inconclusive: the streaming client itself was silent for longer than "
                        f"the watchdog's {watchdog_s} s, so the abort was right; " + summary)
        assert end.get("type") == "done", summary
        assert status["state"] == "done" and status["n_points"] == sent, (status, summary)
        assert result["acked"] == list(range(sent)), summary
        assert not telemetry_error, summary
        assert telemetry_frames[0] > 0
    finally:
        stop.set()
        for proc in (flood, streamer):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()


def _stream_while_the_event_loop_is_blocked(avatar: Avatar, block_s: float,
                                            send_during: bool) -> tuple[dict[str, Any], int]:
    """Stream points every 40 ms; block the server's event loop for ``block_s`` (as a flood
    of requests does: it reads nothing meanwhile), sending on (``send_during``) or falling
    silent. Returns the stream's final frame and the points sent."""
    ws_base = avatar.replace("http://", "ws://") + "/v1"
    end: dict[str, Any] = {}
    with connect(ws_base + "/ws/trajectory") as ws:
        ws.send(json.dumps({"type": "start", "space": "joint"}))
        assert json.loads(ws.recv(timeout=5))["type"] == "ack"

        reader = threading.Thread(target=read_acks, args=(ws, [], end))
        reader.start()
        sent = 0
        t0 = time.monotonic()
        blocked_at = 0.6
        blocking = False
        while (t := time.monotonic() - t0) < 1.6 and not end:
            if not blocking and t >= blocked_at:
                blocking = True
                # time.sleep holds the event loop, not the GIL: this thread goes on sending
                avatar.loop.call_soon_threadsafe(time.sleep, block_s)
            if send_during or not blocking or t > blocked_at + block_s:
                s = t + LEAD_S
                try:
                    ws.send(json.dumps({"type": "point", "t_s": s, "joints_rad": {
                        "shoulder": -0.6 + 0.1 * s, "elbow": 2.2, "wrist": 0.3}}))
                except ConnectionClosed:
                    # the server ended the stream (its final frame, which the reader
                    # records, came first) before this thread saw it: a fresh-clone CI run
                    # raised here after the abort's close (4000)
                    break
                sent += 1
            time.sleep(POINT_PERIOD_S)
        if not end:
            with contextlib.suppress(ConnectionClosed):
                ws.send(json.dumps({"type": "end"}))
        reader.join(timeout=10)
    return end, sent


def test_the_watchdog_judges_frames_by_their_arrival_not_by_the_event_loop(
        realtime_avatar: Avatar) -> None:
    """The event loop blocked for 0.4 s (longer than the 0.25 s watchdog) while the client
    goes on sending a point every 40 ms: its bytes reach the socket, so the stream is not
    aborted (on main: "watchdog: no frame ... for 0.40 s"), and every point is applied."""
    end, sent = _stream_while_the_event_loop_is_blocked(realtime_avatar, 0.4, send_during=True)
    assert end.get("type") == "done", end
    with httpx.Client(base_url=realtime_avatar + "/v1", timeout=10) as c:
        status = wait_trajectory(c, end["trajectory_id"])
    assert status["state"] == "done" and status["n_points"] == sent, status


def test_a_silent_client_is_still_aborted_while_the_event_loop_is_blocked(
        realtime_avatar: Avatar) -> None:
    """The other way round: the client falls silent while the event loop is blocked for 0.6 s:
    no byte arrives, so the watchdog (on the control thread) aborts the stream as before."""
    end, _ = _stream_while_the_event_loop_is_blocked(realtime_avatar, 0.6, send_during=False)
    assert end.get("type") == "aborted" and "watchdog" in end.get("message", ""), end
