"""The joints' fast path (server/fastpath.py) answers exactly what the application answers.

Two apps of the same settings share one stub controller (deterministic answers, refusals on
demand): the app as served (the fast path innermost) and a reference app with the fast path
taken out of its middleware. Every request, the success of a read and of a goal, and every
way off it (bad bodies, other content types, refusals of each kind, a bug, the access guard
and the body limit), must come back with the same status, the same headers (the date aside)
and the same bytes from both; the controller must have been called with the same arguments.
A spy on what lies behind the fast path proves that it, not the application, answered the
successes.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from protocol.messages import JointState
from protocol.settings import Settings
from server.backends.interface import JointFault
from server.control import errors as domain
from server.errors import FieldError
from server.fastpath import JointFastPath
from server.main import create_app
from server.planning import JointMove, joint_index

TOKEN = "s3cret-token"


class StubController:
    """What the two routes call, deterministic; ``fail`` raises instead of answering."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.fail: BaseException | None = None

    def joint_state(self, name: str) -> JointState:
        joint_index(name)
        self.calls.append(("joint_state", name))
        if self.fail is not None:
            raise self.fail
        # floats whose shortest form differs between writers (1e-05, 0.1 + 0.2), a None,
        # a string with a non-ASCII character and a quote
        return JointState(name=name, position_rad=0.1 + 0.2, velocity_rad_s=-1e-05,
                          goal_rad=1.5707963267948966, torque_enabled=True, moving=False,
                          load=None, voltage_v=12.0, temperature_c=None,
                          error="overheat \"é\"", fault=None)

    def move_joint(self, name: str, position: float, duration: float | None,
                   speed: float | None) -> JointMove:
        joint_index(name)
        self.calls.append(("move_joint", name, position, duration, speed))
        if self.fail is not None:
            raise self.fail
        return JointMove(index=joint_index(name), start_rad=0.30000000000000004,
                         target_rad=position, duration_s=duration or 1e-07,
                         t0_s=12.5) if speed is None else \
            JointMove(index=0, start_rad=-2.5, target_rad=position, duration_s=2.0 / speed,
                      t0_s=0.0)


class AwaitableStub(StubController):
    """A controller with ``move_joint_async`` (the control process's): both paths must await
    it, never block on ``move_joint``."""

    def move_joint(self, name: str, position: float, duration: float | None,
                   speed: float | None) -> JointMove:
        raise AssertionError("move_joint called where move_joint_async exists")

    async def move_joint_async(self, name: str, position: float, duration: float | None,
                               speed: float | None) -> JointMove:
        await asyncio.sleep(0)
        return StubController.move_joint(self, name, position, duration, speed)


def _without_fast_path(app: FastAPI) -> FastAPI:
    app.user_middleware = [m for m in app.user_middleware if m.cls is not JointFastPath]
    return app


def _fast_path_of(app: FastAPI) -> JointFastPath:
    """The app's JointFastPath instance (its middleware stack, walked through ``.app``)."""
    if app.middleware_stack is None:
        app.middleware_stack = app.build_middleware_stack()
    node: Any = app.middleware_stack
    for _ in range(30):
        if isinstance(node, JointFastPath):
            return node
        node = getattr(node, "app", None)
    raise AssertionError("no JointFastPath in the middleware stack")


class Pair:
    """The served app and the reference app, one stub controller, and a spy counting the
    requests that went past the fast path into the application."""

    def __init__(self, settings: Settings, token: str | None,
                 stub: StubController | None = None) -> None:
        self.stub = stub if stub is not None else StubController()
        self.fast_app = create_app(settings, token=token)
        self.ref_app = _without_fast_path(create_app(settings, token=token))
        for app in (self.fast_app, self.ref_app):
            app.state.controller = self.stub
        fast = _fast_path_of(self.fast_app)
        inner = fast.app
        self.passed_on = 0

        async def spy(scope: Any, receive: Any, send: Any) -> None:
            self.passed_on += 1
            await inner(scope, receive, send)

        fast.app = spy
        with pytest.raises(AssertionError):
            _fast_path_of(self.ref_app)
        # in process, no lifespan: the stub is the controller; a bug is a 500, not a raise
        self.url = f"http://{settings.server.host}:{settings.server.port}"  # a Host it knows
        self.loop = asyncio.new_event_loop()

    def close(self) -> None:
        self.loop.close()

    def _send(self, app: FastAPI, method: str, url: str, **kw: Any) -> httpx.Response:
        async def go() -> httpx.Response:
            transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
            async with httpx.AsyncClient(transport=transport, base_url=self.url) as client:
                return await client.request(method, url, **kw)
        return self.loop.run_until_complete(go())

    def both(self, method: str, url: str, **kw: Any) -> tuple[int, bytes]:
        """Send to both; assert the same answer and the same controller calls."""
        self.stub.calls.clear()
        a = self._send(self.fast_app, method, url, **kw)
        fast_calls = list(self.stub.calls)
        self.stub.calls.clear()
        b = self._send(self.ref_app, method, url, **kw)
        assert (a.status_code, a.content) == (b.status_code, b.content), (method, url, kw)
        heads = [(k, v) for k, v in a.headers.multi_items() if k != "date"]
        assert heads == [(k, v) for k, v in b.headers.multi_items() if k != "date"]
        assert fast_calls == self.stub.calls
        return a.status_code, a.content


@pytest.fixture
def pair(virtual_settings: Settings) -> Iterator[Pair]:
    p = Pair(virtual_settings, None)
    yield p
    p.close()


def test_reads_answer_the_same_and_skip_the_application(pair: Pair) -> None:
    for name in ("shoulder", "elbow", "wrist"):
        status, body = pair.both("GET", f"/v1/joints/{name}")
        assert status == 200 and f'"name":"{name}"'.encode() in body
        assert b"0.30000000000000004" in body and "é".encode() in body
    pair.both("GET", "/v1/joints/shoulder?verbose=1")
    assert pair.passed_on == 0, "the fast path did not answer the reads"


def test_goals_answer_the_same_and_skip_the_application(pair: Pair) -> None:
    for body in ({"position_rad": 0.2}, {"position_rad": -1}, {"position_rad": 0.5,
                                                                  "duration_s": 2.5},
                 {"position_rad": 1.0, "speed_rad_s": 0.25},
                 {"position_rad": 0.2, "duration_s": None}):
        status, answer = pair.both("PUT", "/v1/joints/wrist", json=body)
        assert status == 202 and b'"name":"wrist"' in answer
        assert pair.stub.calls == [("move_joint", "wrist", body["position_rad"],
                                    body.get("duration_s"), body.get("speed_rad_s"))]
    assert pair.passed_on == 0, "the fast path did not answer the goals"


@pytest.mark.parametrize("content", [
    b'{"position_rad": "0.2"}', b'{"position_rad": true}', b'{"position_rad": NaN}',
    b'{"position_rad": Infinity}', b'{"position_rad": 1e400}', b"{}", b'{"position": 0.2}',
    b'{"position_rad": 0.2, "extra": 1}', b'{"position_rad": 0.2, "duration_s": 1, '
    b'"speed_rad_s": 1}', b'{"position_rad": 0.2, "duration_s": -1}',
    b'{"position_rad": 0.2, "duration_s": 601}', b'{"position_rad": 0.2, "speed_rad_s": 0}',
    b"{not json", b"", b"[0.2]", b"null", b"0.2", b'{"position_rad": 0.2',
    "{\"position_rad\": 0.2, \"é\": 1}".encode(), b"\xff\xfe",
])
def test_bad_bodies_answer_the_same_422(pair: Pair, content: bytes) -> None:
    status, body = pair.both("PUT", "/v1/joints/shoulder", content=content,
                             headers={"Content-Type": "application/json"})
    assert status == 422 and b'"field"' in body
    assert not [c for c in pair.stub.calls if c[0] == "move_joint"]


@pytest.mark.parametrize("content_type", [None, "text/plain", "application/json; charset=utf-8",
                                          "APPLICATION/JSON", "application/merge-patch+json"])
def test_other_content_types_answer_the_same(pair: Pair, content_type: str | None) -> None:
    headers = {} if content_type is None else {"Content-Type": content_type}
    pair.both("PUT", "/v1/joints/elbow", content=b'{"position_rad": 2.0}', headers=headers)


@pytest.mark.parametrize("method,url", [
    ("GET", "/v1/joints/knee"), ("PUT", "/v1/joints/knee"), ("GET", "/v1/joints/shoulder/"),
    ("GET", "/v1/joints/Shoulder"), ("HEAD", "/v1/joints/shoulder"),
    ("POST", "/v1/joints/shoulder"), ("DELETE", "/v1/joints/wrist"), ("GET", "/v1/joints"),
    ("GET", "/v1/joints/"), ("GET", "/v1/joints/shoulder/torque"),
    ("PUT", "/v1/joints/shoulder/torque"), ("GET", "/v1/joints/%73houlder"),
])
def test_other_routes_answer_the_same(pair: Pair, method: str, url: str) -> None:
    pair.both(method, url, json={"position_rad": 0.1} if method in ("PUT", "POST") else None)


REFUSALS: list[Callable[[], BaseException]] = [
    lambda: domain.EmergencyStopEngaged(), lambda: domain.TorqueOff("wrist"),
    lambda: domain.TrajectoryRunning("t-1"), lambda: domain.LoopStopped("the loop died"),
    lambda: FieldError("position_rad", "beyond the limit [-1.5708, 1.5708] rad"),
    lambda: JointFault("wrist", "overload"), lambda: RuntimeError("a bug"),
]


@pytest.mark.parametrize("make", REFUSALS)
def test_refusals_answer_the_same(pair: Pair, make: Callable[[], BaseException]) -> None:
    pair.stub.fail = make()
    status, _ = pair.both("PUT", "/v1/joints/wrist", json={"position_rad": 0.2})
    assert status >= 400
    status_get, _ = pair.both("GET", "/v1/joints/wrist")
    assert status_get == status  # the same kind, the same answer on either route


def test_the_guard_and_the_body_limit_still_come_first(virtual_settings: Settings) -> None:
    s = virtual_settings.model_copy(update={"server": virtual_settings.server.model_copy(
        update={"max_body_bytes": 64})})
    p = Pair(s, TOKEN)
    goal = {"position_rad": 0.2}
    auth = {"Authorization": f"Bearer {TOKEN}"}
    big = b'{"position_rad": 0.2, "duration_s": 1.0' + b" " * 64 + b"}"
    refused: list[tuple[int, str, dict[str, Any]]] = [
        (401, "PUT", {"json": goal}),
        (403, "PUT", {"json": goal, "headers": {"Authorization": "Bearer wrong"}}),
        (403, "PUT", {"json": goal, "headers": {**auth, "Origin": "http://evil.example"}}),
        (400, "PUT", {"json": goal, "headers": {**auth, "Host": "evil.example"}}),
        (400, "GET", {"headers": {"Host": "evil.example"}}),
        (413, "PUT", {"content": big, "headers": {**auth, "Content-Type": "application/json"}}),
    ]
    for status, method, kw in refused:
        assert p.both(method, "/v1/joints/wrist", **kw)[0] == status, kw
        assert p.stub.calls == [], "the controller was reached past a refusal"
    assert p.both("PUT", "/v1/joints/wrist", json=goal, headers=auth)[0] == 202
    assert p.both("GET", "/v1/joints/wrist")[0] == 200  # reads are open
    p.close()


@pytest.mark.parametrize("make", [lambda: None, *REFUSALS[:2], REFUSALS[-1]])
def test_an_awaitable_controller_is_awaited_on_both_paths(
        virtual_settings: Settings, make: Callable[[], BaseException | None]) -> None:
    p = Pair(virtual_settings, None, AwaitableStub())
    p.stub.fail = make()
    status, _ = p.both("PUT", "/v1/joints/elbow", json={"position_rad": 2.0, "duration_s": 1.0})
    assert (status == 202) == (p.stub.fail is None) and status in (202, 409, 500)
    assert p.stub.calls == [("move_joint", "elbow", 2.0, 1.0, None)]
    assert p.passed_on == 0  # answered (or refused) by the fast path itself
    p.close()


def test_uvicorn_runs_on_httptools_and_uvloop_and_falls_back_where_missing(
        virtual_settings: Settings, monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    import server.main as main
    assert main.fast_http_missing() == []  # dependencies of the project
    opts = main.uvicorn_options(virtual_settings)
    assert (opts["http"], opts["loop"]) == ("httptools", "uvloop")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "uvloop" else real(name, *a))
    assert main.fast_http_missing() == ["uvloop"]
    opts = main.uvicorn_options(virtual_settings)
    assert (opts["http"], opts["loop"]) == ("httptools", "asyncio")
    assert opts["ws"].__name__ == "LimitedWebSocketProtocol"  # the limits stay
