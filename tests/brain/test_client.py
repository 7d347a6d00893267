"""The brain's Avatar client over a real uvicorn: typed answers, the server's own words in
errors, retries on connect, and a streamed trajectory acknowledged to the end."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import httpx
import pytest

from brain.client import AvatarClient, AvatarError
from protocol.messages import TrajectoryCreate, TrajectoryPoint
from protocol.scenario import Footwork, load_scenario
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
        assert [a.type for a in acks[1:6]] == ["ack"] * 5
        assert acks[-1].type == "done"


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


def _footwork(*frames: tuple[float, float]) -> Footwork:
    return Footwork.model_validate({"frames": [{"t_s": t, "offset_m": x} for t, x in frames]})


def test_footwork_velocities_centre_each_ramp_on_the_scripts_corner() -> None:
    from brain.client import FOOTWORK_SAFETY_S, footwork_deviation_bound, footwork_velocities

    # 0.15 m/s from 0.8 s to 1.8 s, a = 0.5 m/s²: each ramp takes 0.3 s, sent 0.15 s early
    fw = _footwork((0.8, 0.0), (1.8, 0.15))
    go, halt = footwork_velocities(fw, 0.5, 0.5)
    assert (go.t_s, go.velocity_m_s) == (pytest.approx(0.65), pytest.approx(0.15))
    assert go.duration_s == pytest.approx(1.65 - 0.65 + FOOTWORK_SAFETY_S)
    assert (halt.t_s, halt.velocity_m_s, halt.duration_s) == (pytest.approx(1.65), 0.0, None)
    assert footwork_deviation_bound(fw, 0.5) == pytest.approx(0.15 ** 2 / (8 * 0.5))
    # an advance then a retreat: three changes of velocity, the middle one of 0.3 m/s
    fw = _footwork((0.5, 0.0), (1.5, 0.1), (2.0, 0.05), (3.0, 0.05))
    cmds = footwork_velocities(fw, 0.5, 0.5)
    assert [c.velocity_m_s for c in cmds] == [pytest.approx(0.1), pytest.approx(-0.1), 0.0]
    assert [c.t_s for c in cmds] == [pytest.approx(0.4), pytest.approx(1.3), pytest.approx(1.9)]
    # a script that does not move asks nothing
    assert footwork_velocities(_footwork((0.0, 0.0), (1.0, 0.0)), 0.5, 0.5) == []


@pytest.mark.parametrize(("frames", "message"), [
    (((0.2, 0.0), (0.6, 0.4)), r"footwork.frames\[1\]: .* 1.000 m/s, beyond the base's "
                               r"max_speed_m_s 0.5"),
    (((0.5, 0.0), (0.7, 0.06)), r"footwork.frames\[1\]: .* the ramps would overlap"),
    (((0.1, 0.0), (1.1, 0.2)), r"footwork.frames\[0\]: the base needs 0.400 s .* start the "
                               r"motion at t_s ≥ 0.200 s"),
])
def test_a_footwork_the_base_cannot_follow_is_refused_naming_the_frame(
        frames: tuple[tuple[float, float], ...], message: str) -> None:
    from brain.client import footwork_velocities

    with pytest.raises(ValueError, match=message):
        footwork_velocities(_footwork(*frames), 0.5, 0.5)


def test_check_footwork_names_what_the_base_lacks() -> None:
    from brain.run import check_footwork
    from protocol.messages import BaseState

    s = load_scenario(CONFIG / "scenarios" / "advance-riposte.yaml")
    base = BaseState(mode="virtual", position_m=0.3, heading_rad=0.0, velocity_m_s=0.0,
                     limits_m=(-1.0, 1.0), max_speed_m_s=0.5, max_accel_m_s2=0.5)
    check_footwork(s, base)
    with pytest.raises(ValueError, match="footwork: .* the Avatar has no wheeled base"):
        check_footwork(s, BaseState(mode="none", position_m=0.0, heading_rad=0.0,
                                    velocity_m_s=0.0))
    with pytest.raises(ValueError, match=r"footwork.frames\[1\].offset_m: 0.15 m is beyond"):
        check_footwork(s, base.model_copy(update={"limits_m": (-0.1, 0.1)}))
    with pytest.raises(ValueError, match="max_speed_m_s 0.1"):
        check_footwork(s, base.model_copy(update={"max_speed_m_s": 0.1}))
    check_footwork(s.model_copy(update={"footwork": None}), base)  # nothing to check


def test_a_last_correction_shorter_than_the_servers_done_tolerance_is_made() -> None:
    """The last move of a footwork may be shorter than the Avatar's tolerance for a finished
    move (2 mm): the base reads "not moving" until the move's first tick. The client waits for
    it to start, then to end at the script's last offset (before, follow_footwork returned at
    once: here with the base still 1.5 mm short, in a fresh-clone CI run 0.7 mm short and
    moving)."""
    from protocol.settings import load_settings

    with run_avatar(load_settings(CONFIG / "virtual.toml")) as url, AvatarClient(url) as c:
        c.base_move(-0.0015)
        deadline = time.monotonic() + 5
        start = c.base()
        while (start.moving or abs(start.position_m + 0.0015) > 1e-4) and \
                time.monotonic() < deadline:  # the same short move, waited for here
            time.sleep(0.02)
            start = c.base()
        assert not start.moving and start.position_m == pytest.approx(-0.0015, abs=1e-4)
        # a script that stands still at 0: nothing but the last correction, 1.5 mm
        c.follow_footwork(_footwork((0.0, 0.0), (0.1, 0.0)), time.monotonic())
        end = c.base()
        assert not end.moving and end.position_m == pytest.approx(0.0, abs=5e-4), end


def test_the_base_follows_a_footwork_on_a_clock_and_ends_at_its_last_offset() -> None:
    """Real time (the script's clock is the wall clock): the base gets the velocity commands
    and a last move, and rests at the script's last offset. How closely it tracked the script
    in time is measured by `brain run`, not asserted here (it depends on the machine's load)."""
    from protocol.settings import load_settings

    fw = _footwork((0.3, 0.0), (1.0, 0.1), (1.6, 0.04))
    with run_avatar(load_settings(CONFIG / "virtual.toml")) as url, AvatarClient(url) as c:
        answers = c.follow_footwork(fw, time.monotonic())
        assert [a.commanded_m_s for a in answers[:3]] == [pytest.approx(0.1 / 0.7),
                                                         pytest.approx(-0.1), 0.0]
        end = c.base()
        assert not end.moving
        # the last move leaves less than FOOTWORK_CORRECTION_M; the virtual base lands on its
        # goal within 0.1 mm
        assert end.position_m == pytest.approx(0.04, abs=1e-3)


def test_a_get_is_retried_while_unreachable_a_command_is_sent_once() -> None:
    """A POST after a dropped connection may have been executed: sending it again could move
    the base twice (issue 15). A GET is safe to repeat."""
    calls: list[str] = []

    def dropped(request: httpx.Request) -> httpx.Response:
        calls.append(request.method)
        raise httpx.RemoteProtocolError("connection dropped", request=request)

    client = AvatarClient("http://avatar.invalid", connect_retries=3, retry_delay_s=0.0)
    client._http = httpx.Client(base_url="http://avatar.invalid/v1",
                                transport=httpx.MockTransport(dropped))
    with client:
        with pytest.raises(AvatarError, match="cannot connect"):
            client.health()
        assert calls == ["GET"] * 3
        calls.clear()
        with pytest.raises(AvatarError, match="cannot connect"):
            client.base_move(0.1)
        assert calls == ["POST"]
