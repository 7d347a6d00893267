"""The fixed-size records in which a goal awaited by the web side's event loop, and its
answer, cross between the web side and the control process (server/control/process.py):
each field comes back as it went, ``None`` included, whatever the reads cut."""

from __future__ import annotations

import itertools
import math
import os

import pytest

from protocol.kinematics import JOINT_NAMES
from server.control.process import (
    GOAL_RECORD,
    MOVED_RECORD,
    RecordReader,
    pack_goal,
    pack_moved,
    unpack_goal,
    unpack_moved,
)
from server.planning import JointMove


@pytest.mark.parametrize(("duration", "speed"), [(None, None), (0.5, None), (None, 0.25),
                                                  (0.0, 0.0), (1e-300, 5e-324)])
def test_a_goal_record_round_trips_with_its_absent_fields(duration: float | None,
                                                          speed: float | None) -> None:
    record = pack_goal(2**64 - 1, 2, -1.25, duration, speed)
    assert len(record) == GOAL_RECORD.size < 512  # an atomic write on any POSIX pipe
    assert unpack_goal(GOAL_RECORD.unpack(record)) == (2**64 - 1, 2, -1.25, duration, speed)


def test_an_answer_record_round_trips_with_every_set_of_joints_moving() -> None:
    move = JointMove(1, -0.1, 0.7, 0.05, 1234.5678)
    for n in range(len(JOINT_NAMES) + 1):
        for moving in itertools.combinations(JOINT_NAMES, n):
            record = pack_moved(7, 99, move, frozenset(moving))
            assert len(record) == MOVED_RECORD.size < 512
            assert unpack_moved(MOVED_RECORD.unpack(record)) == (
                "moved", 7, move, frozenset(moving), 99)


def test_a_float_keeps_every_bit() -> None:
    x = math.nextafter(0.3, 1.0)
    _, _, position, duration, speed = unpack_goal(GOAL_RECORD.unpack(pack_goal(1, 0, x, x, x)))
    assert position == duration == speed == x


@pytest.mark.parametrize("cut", [1, 7, GOAL_RECORD.size - 1, GOAL_RECORD.size,
                                 GOAL_RECORD.size + 1, 1000])
def test_the_reader_gives_whole_records_whatever_the_reads_cut(cut: int) -> None:
    goals = [(i, i % 3, i / 7, None if i % 2 else i / 3, None if i % 5 else 0.1)
             for i in range(60)]
    data = b"".join(pack_goal(*g) for g in goals)
    reader = RecordReader(GOAL_RECORD)
    got = []
    for start in range(0, len(data), cut):
        got += [unpack_goal(r) for r in reader.feed(data[start:start + cut])]
    assert got == goals
    assert reader.feed(b"") == []


def test_a_pipe_hands_back_the_records_written_to_it() -> None:
    """As the two sides use it: records written one by one, read in one go, non-blocking."""
    r, w = os.pipe()
    try:
        os.set_blocking(r, False)
        for i in range(100):
            os.write(w, pack_moved(i, i + 1, JointMove(i % 3, 0.0, i / 10, 0.1, 0.0),
                                   frozenset(JOINT_NAMES[: i % 4])))
        reader = RecordReader(MOVED_RECORD)
        got = []
        while True:
            try:
                data = os.read(r, reader.chunk)
            except BlockingIOError:
                break
            got += [unpack_moved(rec) for rec in reader.feed(data)]
        assert [m[1] for m in got] == list(range(100))
        assert [m[2].target_rad for m in got] == [i / 10 for i in range(100)]
        assert [m[3] for m in got] == [frozenset(JOINT_NAMES[: i % 4]) for i in range(100)]
    finally:
        os.close(r)
        os.close(w)
