"""Every kind of bad input gets its 4xx, naming the field and the reason; the server goes on."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from protocol.messages import MAX_TRAJECTORY_POINTS
from protocol.settings import Settings
from tests.server.conftest import run_avatar, with_avatar

HOME = {"shoulder": -0.6, "elbow": 2.2, "wrist": 0.3}


def jp(t: float, **joints: float) -> dict[str, Any]:
    return {"t_s": t, "joints_rad": {**HOME, **joints}}


def hp(t: float, x1: float, x2: float, alpha: float = 0.0) -> dict[str, Any]:
    return {"t_s": t, "hand_m": [x1, x2], "alpha_rad": alpha}


NAN = b'{"position_rad": NaN}'
INF = b'{"space": "hand", "points": [{"t_s": 1.0, "hand_m": [0.2, Infinity], "alpha_rad": 0}]}'

CASES: list[tuple[str, str, str, Any, int, str, str]] = [
    # id, method, path, body (bytes: raw JSON), status, field, words of the reason
    ("nan", "PUT", "/joints/shoulder", NAN, 422, "position_rad", "finite"),
    ("inf", "POST", "/arm/trajectories", INF, 422, "points[0].hand_m[1]", "finite"),
    ("not json", "PUT", "/joints/shoulder", b'{"position_rad": ', 422, "body", "JSON"),
    ("joint beyond limit", "PUT", "/joints/elbow", {"position_rad": 3.5}, 422,
     "position_rad", "above the elbow's upper limit"),
    ("speed beyond limit", "PUT", "/joints/wrist", {"position_rad": 0.0, "speed_rad_s": 9.0},
     422, "speed_rad_s", "above the wrist's limit 8.000 rad/s"),
    ("duration too short", "PUT", "/joints/wrist", {"position_rad": -1.0, "duration_s": 0.01},
     422, "duration_s", "too short"),
    ("duration and speed", "PUT", "/joints/wrist",
     {"position_rad": 0.0, "duration_s": 1, "speed_rad_s": 1}, 422, "body", "not both"),
    ("unknown joint", "PUT", "/joints/knee", {"position_rad": 0.0}, 404, "knee",
     "unknown joint"),
    ("unknown joint state", "GET", "/joints/knee", None, 404, "knee", "unknown joint"),
    ("unknown joint torque", "PUT", "/joints/knee/torque", {"enabled": False}, 404, "knee",
     "unknown joint"),
    ("unknown field", "PUT", "/joints/wrist", {"position": 0.0}, 422, "position_rad",
     "missing"),
    ("unreachable hand", "POST", "/arm/trajectories",
     {"space": "hand", "points": [hp(0.5, 0.2, 0.0)] * 1 + [hp(1.0, 0.41, 0.02)]}, 422,
     "points[1]", "beyond reach 0.3 m"),
    ("inside inner reach", "POST", "/arm/ik", {"hand_m": [0.0, 0.0], "alpha_rad": 0.0}, 422,
     "hand_m", "inside the inner reach"),
    ("hand point beyond joint limits", "POST", "/arm/trajectories",
     {"space": "hand", "points": [hp(1.0, 0.1, -0.25)]}, 422, "points[0].shoulder",
     "below the lower limit"),
    ("joint point beyond limits", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(1.0, wrist=2.0)]}, 422, "points[0].joints_rad.wrist",
     "above the upper limit"),
    ("times not increasing", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(1.0), jp(2.0), jp(2.0)]}, 422, "points[2].t_s",
     "must be greater than points[1].t_s"),
    ("negative time", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(-1.0)]}, 422, "points[0].t_s", "greater than or equal"),
    ("segment too fast", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(1.0), jp(1.1, elbow=3.0)]}, 422,
     "points[1].joints_rad.elbow", "needs 8.000 rad/s at the elbow, above its limit 6.000"),
    ("hand segment too fast", "POST", "/arm/trajectories",
     {"space": "hand", "points": [hp(1.0, 0.2, 0.0), hp(1.01, 0.2, 0.1)]}, 422, "points[1]",
     "above its limit"),
    ("first point away at t=0", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(0.0, shoulder=0.0)]}, 422,
     "points[0].joints_rad.shoulder", "must be where the arm is"),
    ("too many points", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(1.0 + i) for i in range(MAX_TRAJECTORY_POINTS + 1)]},
     422, "points", "at most 10000"),
    ("no points", "POST", "/arm/trajectories", {"space": "joint", "points": []}, 422,
     "points", "at least 1"),
    ("unknown joint in a point", "POST", "/arm/trajectories",
     {"space": "joint", "points": [{"t_s": 1.0, "joints_rad": {**HOME, "knee": 0.1}}]}, 422,
     "points[0].joints_rad.knee", "unknown joint"),
    ("missing joint in a point", "POST", "/arm/trajectories",
     {"space": "joint", "points": [{"t_s": 1.0, "joints_rad": {"shoulder": 0.0}}]}, 422,
     "points[0].joints_rad.elbow", "missing"),
    ("point of the wrong space", "POST", "/arm/trajectories",
     {"space": "hand", "points": [jp(1.0)]}, 422, "points[0]", "needs hand_m"),
    ("half a hand point", "POST", "/arm/trajectories",
     {"space": "hand", "points": [{"t_s": 1.0, "hand_m": [0.2, 0.0]}]}, 422, "points[0]",
     "go together"),
    ("unknown space", "POST", "/arm/trajectories", {"space": "wrist", "points": [jp(1.0)]},
     422, "space", "'hand' or 'joint'"),
    ("pose too fast", "POST", "/arm/pose",
     {"hand_m": [0.25, 0.1], "alpha_rad": 0.0, "duration_s": 0.01}, 422, "duration_s",
     "too short"),
    ("pose unreachable", "POST", "/arm/pose", {"hand_m": [0.5, 0.0], "alpha_rad": 0.0}, 422,
     "hand_m", "beyond reach"),
    ("fk unknown joint", "POST", "/arm/fk", {"joints_rad": {**HOME, "hip": 1.0}}, 422,
     "joints_rad.hip", "unknown joint"),
    ("scene clock without a scene", "POST", "/arm/trajectories",
     {"space": "joint", "points": [jp(1.0)], "start_with_scene": True}, 409,
     "start_with_scene", "no scene"),
    ("render too large", "GET", "/render.png?width=99999", None, 422, "width", "less than"),
]


@pytest.fixture(scope="module")
def client(virtual_settings: Settings) -> Iterator[httpx.Client]:
    """One server for all the cases: none of them may change its state."""
    with run_avatar(with_avatar(virtual_settings, realtime=False)) as url, \
            httpx.Client(base_url=url + "/v1", timeout=30) as c:
        yield c


@pytest.mark.parametrize(("method", "path", "body", "status", "field", "words"),
                         [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_gets_its_4xx(client: httpx.Client, method: str, path: str, body: Any,
                                status: int, field: str, words: str) -> None:
    if isinstance(body, bytes):
        r = client.request(method, path, content=body,
                           headers={"content-type": "application/json"})
    else:
        r = client.request(method, path, json=body)
    assert r.status_code == status, r.text
    answer = r.json()
    assert answer["detail"][0]["field"] == field, answer
    assert words in answer["detail"][0]["reason"], answer
    assert answer["message"] == f"{field}: {answer['detail'][0]['reason']}"
    # nothing moved, and the server goes on serving
    assert all(not j["moving"] for j in client.get("/joints").json())
    assert client.get("/health").json()["status"] == "ok"
