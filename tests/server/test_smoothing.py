"""Jerk-limited goals (issue 17, "smooth motion on servos"): ``server/control/smoothing.py``.

The goal sequence the control loop sends is checked by finite differences: the k-th difference
of positions sampled every dt, over dt^k, is an average of the k-th derivative of the motion
between the samples, so it is bounded by that derivative's limit. Without the generator (the
clamp alone) a step of the goal reaches the speed limit in one tick: an acceleration of
v_max / dt, 600 rad/s² at 100 Hz, which the first test shows fails the bound.
"""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from protocol.errors import SettingsError
from protocol.kinematics import JOINT_NAMES
from protocol.messages import TrajectoryPoint
from protocol.settings import Settings, load_settings, parse_settings
from server.control.motion import MotionSupervisor
from server.control.smoothing import JerkLimiter
from tests.server.conftest import run_avatar, wait_trajectory

DT = 0.01
ACC = np.array([40.0, 40.0, 60.0])  # rad/s²
JERK = np.array([800.0, 800.0, 1200.0])  # rad/s³
REL = 1e-6  # relative slack of the bounds (floating point only)


def smoothed_settings(acc: np.ndarray = ACC, jerk: np.ndarray = JERK) -> Settings:
    data = load_settings("config/virtual.toml").model_dump()
    for i, name in enumerate(JOINT_NAMES):
        data["joints"][name]["max_acceleration_rad_s2"] = float(acc[i])
        data["joints"][name]["max_jerk_rad_s3"] = float(jerk[i])
    data["avatar"]["realtime"] = False
    return parse_settings(data)


def derivatives(goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity, acceleration and jerk of a ``(n, 3)`` goal sequence, by finite differences."""
    v = np.diff(goals, axis=0) / DT
    return v, np.diff(v, axis=0) / DT, np.diff(v, n=2, axis=0) / DT**2


def assert_within(goals: np.ndarray, m: MotionSupervisor, acc: np.ndarray = ACC,
                  jerk: np.ndarray = JERK) -> None:
    v, a, j = derivatives(goals)
    assert (goals >= m.lower).all() and (goals <= m.upper).all()
    assert (np.abs(v) <= m.max_speed * (1 + REL)).all(), np.abs(v).max(axis=0)
    assert (np.abs(a) <= acc * (1 + REL)).all(), np.abs(a).max(axis=0)
    assert (np.abs(j) <= jerk * (1 + REL)).all(), np.abs(j).max(axis=0)


def run_ticks(m: MotionSupervisor, clock: list[float], n: int) -> np.ndarray:
    """``n`` ticks of the loop's goal step (``ControlLoop._tick``: reference, then clamp)."""
    goals = [m.goal.copy()]
    for _ in range(n):
        clock[0] += DT
        goals.append(m.next_goal(m.reference(clock[0])).copy())
        m.end_moves()
    return np.array(goals)


def supervisor(settings: Settings) -> tuple[MotionSupervisor, list[float]]:
    clock = [0.0]
    return MotionSupervisor(settings, DT, lambda: clock[0]), clock


def test_a_joint_step_is_jerk_limited_and_arrives_exactly() -> None:
    m, clock = supervisor(smoothed_settings())
    assert m.smoother is not None
    start = m.goal.copy()
    m.move_joint("elbow", 1.0, None, None)
    goals = run_ticks(m, clock, 300)
    assert_within(goals, m)
    e = JOINT_NAMES.index("elbow")
    assert goals[-1, e] == 1.0 and not m.moves  # exactly there, and the move has ended
    # towards the target all the way, and past it by under a milliradian (measured 0.9 mrad
    # on a 6 rad/s ramp: server/control/smoothing.py)
    assert goals[:, e].min() > 1.0 - 1e-3
    assert (np.diff(goals[: np.argmin(goals[:, e]) + 1, e]) <= 1e-12).all()
    assert (goals[:, [0, 2]] == start[[0, 2]]).all()


def test_the_clamp_alone_is_not_jerk_limited() -> None:
    """The same step without the generator breaks the acceleration bound in one tick (the
    defect this module answers); its goals still stay within the limits and speeds."""
    settings = load_settings("config/virtual.toml")
    m, clock = supervisor(settings)
    assert m.smoother is None
    m.move_joint("elbow", 1.0, None, None)
    goals = run_ticks(m, clock, 300)
    _, a, _ = derivatives(goals)
    assert np.abs(a).max() > 10 * ACC.max()
    with pytest.raises(AssertionError):
        assert_within(goals, m)


def test_a_trajectory_with_corners_is_tracked_within_the_limits() -> None:
    """A joint trajectory that reverses at full speed, and runs into the upper limits: the
    goals stay jerk-limited, inside the limits, and end on the last point."""
    m, clock = supervisor(smoothed_settings())
    q0 = m.goal.copy()
    upper = m.upper
    points = [TrajectoryPoint(t_s=0.25, joints_rad={"shoulder": float(q0[0]) + 1.2,
                                                    "elbow": float(q0[1]) - 1.2,
                                                    "wrist": float(q0[2]) + 1.0}),
              TrajectoryPoint(t_s=0.5, joints_rad={"shoulder": float(q0[0]),
                                                   "elbow": float(q0[1]),
                                                   "wrist": float(q0[2])}),
              TrajectoryPoint(t_s=1.0, joints_rad={n: float(upper[i]) for i, n in
                                                  enumerate(JOINT_NAMES)})]
    traj = m.start_trajectory("joint", points, False)
    goals = run_ticks(m, clock, 400)
    assert_within(goals, m)
    assert np.abs(goals[-1] - upper).max() < 1e-6
    assert traj.plan is not None


def test_a_halt_stops_at_once_and_restarts_at_rest() -> None:
    """A stop is not smoothed: the goal is where the joints are at once; the next motion
    starts from rest there, jerk-limited again."""
    m, clock = supervisor(smoothed_settings())
    m.move_joint("shoulder", 1.2, None, None)
    run_ticks(m, clock, 20)
    assert m.smoother is not None and abs(m.smoother.velocity[0]) > 3.0
    m.present = m.goal + np.array([0.01, 0.0, 0.0])  # the servo trails its goal
    m.halt()
    assert (m.goal == m.present).all() and not m.smoother.velocity.any()
    goals = run_ticks(m, clock, 5)
    assert (goals == m.present).all()  # nothing moves until a new command
    m.move_joint("shoulder", -0.5, None, None)
    assert_within(run_ticks(m, clock, 300), m)


@pytest.mark.parametrize(("change", "field"), [
    ({"elbow": {"max_jerk_rad_s3": None}}, "max_jerk_rad_s3"),
    ({"wrist": {"max_acceleration_rad_s2": None, "max_jerk_rad_s3": None}},
     "wrist.max_acceleration_rad_s2"),
    ({"shoulder": {"max_jerk_rad_s3": -1.0}}, "max_jerk_rad_s3"),
])
def test_incomplete_or_bad_limits_are_refused_naming_the_field(change: dict, field: str) -> None:
    data = smoothed_settings().model_dump()
    for joint, values in change.items():
        data["joints"][joint].update(values)
    with pytest.raises(SettingsError, match=field.replace(".", r"\.")):
        parse_settings(data)


def test_the_limiter_tracks_a_moving_reference_without_lag_at_steady_speed() -> None:
    """Following a reference that moves at a constant speed (well inside the limits), the
    goal catches up and converges onto it (feed-forward and feedback), neither trailing nor
    leading it by a tick; it never runs ahead of it while catching up."""
    lim = JerkLimiter(DT, np.full(3, -9.0), np.full(3, 9.0), np.full(3, 6.0), ACC, JERK,
                      np.zeros(3))
    speed = np.array([0.5, -0.3, 1.0])
    refs = np.array([speed * DT * k for k in range(1, 400)])
    out = np.array([lim.step(r) for r in refs])
    lag = (refs - out) * np.sign(speed)
    assert np.abs(lag[-1]).max() < 1e-9
    assert (lag > -1e-9).all()
    assert lim.errors == 0


def test_near_a_limit_the_limiter_brakes_before_it() -> None:
    """A reference that runs into the upper limit at full speed: the generator's own goal
    (before the clamp) passes the limit by less than a micro-radian (its feedback settling:
    the clamp after it holds the limit exactly), and arrives on it."""
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    lim = JerkLimiter(DT, lower, upper, np.full(3, 6.0), ACC, JERK, np.zeros(3))
    out = np.array([lim.step(np.clip(np.full(3, 6.0 * DT * k), lower, upper))
                    for k in range(1, 300)])
    assert (out <= upper + 1e-6).all()
    assert np.abs(out[-1] - upper).max() < 1e-6


def test_a_smoothed_virtual_avatar_moves_and_reports_over_a_socket() -> None:
    """End to end: a real (virtual, PyBullet) Avatar with jerk-limited goals moves a joint
    and runs a trajectory to done over REST."""
    with run_avatar(smoothed_settings()) as url, httpx.Client(base_url=url + "/v1",
                                                              timeout=10) as c:
        r = c.post("/arm/trajectories", json={"space": "joint", "points": [
            {"t_s": 0.3, "joints_rad": {"shoulder": 0.0, "elbow": 2.0, "wrist": 0.0}}]})
        assert r.status_code == 202, r.text
        status = wait_trajectory(c, r.json()["id"])
        assert status["state"] == "done", status
        joints = {j["name"]: j["position_rad"] for j in c.get("/joints").json()}
        assert abs(joints["shoulder"]) < 0.02 and abs(joints["elbow"] - 2.0) < 0.02
