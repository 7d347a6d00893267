"""The brain's Avatar client over a real uvicorn: typed answers, the server's own words in
errors, retries on connect, and a streamed trajectory acknowledged to the end."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from brain.client import AvatarClient, AvatarError
from protocol.messages import TrajectoryCreate, TrajectoryPoint
from protocol.scenario import load_scenario
from protocol.settings import Settings
from tests.conftest import CONFIG
from tests.server.conftest import Avatar, run_avatar, with_avatar


@pytest.fixture(scope="module")
def avatar(virtual_settings: Settings) -> Iterator[Avatar]:
    with run_avatar(with_avatar(virtual_settings, realtime=False)) as url:
        yield url


def test_typed_answers(avatar: Avatar) -> None:
    with AvatarClient(avatar) as c:
        assert c.wait_healthy().mode == "virtual"
        robot = c.robot()
        assert [j.name for j in robot.joints] == ["shoulder", "elbow", "wrist"]
        scenario = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
        # the scenario's start pose first: at the server's home the foil is inside the body
        assert c.wait_trajectory(c.pose((0.2389, -0.0816), 0.59).id).state == "done"
        st = c.put_scene(scenario.model_dump(mode="json"))
        assert st.loaded and st.name == "parry-riposte"
        assert c.events() == []


def test_errors_carry_what_the_server_said(avatar: Avatar) -> None:
    with AvatarClient(avatar) as c:
        traj = TrajectoryCreate(space="hand", points=[
            TrajectoryPoint(t_s=0.5, hand_m=(0.2, 0.0), alpha_rad=0.0),
            TrajectoryPoint(t_s=1.0, hand_m=(0.9, 0.0), alpha_rad=0.0)])
        with pytest.raises(AvatarError) as info:
            c.send_trajectory(traj)
        err = info.value
        assert err.status == 422
        assert err.message.startswith("points[1]")
        assert "beyond reach" in err.message
        assert err.detail and err.detail[0]["field"] == "points[1]"


def test_trajectory_and_stream(avatar: Avatar) -> None:
    with AvatarClient(avatar) as c:
        c.release()
        c.wait_trajectory(c.pose((0.2, -0.05), 0.3).id)
        st = c.send_trajectory(TrajectoryCreate(space="hand", points=[
            TrajectoryPoint(t_s=0.3, hand_m=(0.22, -0.02), alpha_rad=0.3)]))
        assert c.wait_trajectory(st.id).state == "done"
        points = [TrajectoryPoint(t_s=0.1 * (i + 1), hand_m=(0.22 - 0.005 * i, -0.02),
                                  alpha_rad=0.3) for i in range(5)]
        acks = c.stream_trajectory(points, space="hand")
        assert [a["type"] for a in acks[1:6]] == ["ack"] * 5
        assert acks[-1]["type"] == "done"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_unreachable_server_is_a_clear_error_after_retries() -> None:
    port = _free_port()
    t0 = time.monotonic()
    with AvatarClient(f"http://127.0.0.1:{port}", connect_retries=3, retry_delay_s=0.05) as c:
        with pytest.raises(AvatarError, match=f"cannot connect to http://127.0.0.1:{port}"):
            c.health()
    assert time.monotonic() - t0 >= 0.05 * (1 + 2)  # it did retry


def test_footwork_becomes_base_commands_that_move_the_base() -> None:
    from brain.client import footwork_commands
    from protocol.settings import load_settings

    advance = load_scenario(CONFIG / "scenarios" / "advance.yaml")
    assert advance.footwork is not None
    assert footwork_commands(advance.footwork) == [(0.2, pytest.approx(0.2), pytest.approx(0.4))]
    # real time: the script's times are wall-clock times
    with run_avatar(load_settings(CONFIG / "virtual.toml")) as url, AvatarClient(url) as c:
        assert c.base().position_m == 0.0
        t0 = time.monotonic()
        [answer] = c.play_footwork(advance.footwork)
        assert answer.goal_m == pytest.approx(0.2)
        assert time.monotonic() - t0 == pytest.approx(0.2, abs=0.1)
        deadline = time.monotonic() + 5
        while c.base().moving and time.monotonic() < deadline:
            time.sleep(0.02)
        assert c.base().position_m == pytest.approx(0.2, abs=5e-3)
        c.base_move(-0.1)
        time.sleep(0.05)
        c.base_stop()
        assert c.base().commanded_m_s == 0.0
