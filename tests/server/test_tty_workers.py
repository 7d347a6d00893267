"""The kernel's tty workers at SCHED_FIFO (``server.control.tty_workers``, issue 17): found by
name, raised while entered, their former policy back on leaving; refused with a clear message
where the system refuses it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from server.control.tty_workers import RealtimeTtyWorkers, main, unbound_workers
from tests.conftest import REPO

ROOT = os.geteuid() == 0


def _policy(pid: int) -> tuple[int, int] | None:
    try:
        return os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority
    except ProcessLookupError:
        return None


def test_the_unbound_workers_are_found_by_name(tmp_path: Path) -> None:
    for pid, comm in ((12, "kworker/u8:1-events_unbound"), (13, "kworker/1:2"), (14, "python"),
                      (15, "kworker/u9:0")):
        (tmp_path / str(pid)).mkdir()
        (tmp_path / str(pid) / "comm").write_text(comm + "\n")
    (tmp_path / "self").mkdir()  # not a pid
    (tmp_path / "16").mkdir()  # gone before its comm was read
    assert unbound_workers(tmp_path) == [12, 15]
    assert unbound_workers(tmp_path / "nowhere") == []


def test_a_priority_outside_sched_fifos_range_is_refused() -> None:
    with pytest.raises(ValueError, match="priority: 100 is outside"):
        RealtimeTtyWorkers(100)


@pytest.mark.skipif(not ROOT, reason="setting a kernel thread's policy needs root")
def test_the_workers_are_raised_while_entered_and_put_back_after() -> None:
    before = {pid: _policy(pid) for pid in unbound_workers()}
    assert before, "no kworker/u thread on this kernel"
    with RealtimeTtyWorkers(12) as workers:
        assert workers.raised >= 1
        now = {pid: _policy(pid) for pid in unbound_workers()}
        # every worker alive at the scan runs at SCHED_FIFO 12 (a newer one within RESCAN_S)
        raised = [pid for pid in now if pid in before and now[pid] is not None]
        assert raised and all(now[pid] == (os.SCHED_FIFO, 12) for pid in raised), now
    after = {pid: _policy(pid) for pid in before}
    assert all(after[pid] == before[pid] for pid in before if after[pid] is not None), \
        (before, after)


@pytest.mark.skipif(not ROOT, reason="drops root to see the refusal")
def test_without_the_privilege_the_command_says_so_and_exits_non_zero() -> None:
    """In a forked child that has dropped root (no exec: this interpreter lives under /root,
    which the user ``nobody`` cannot open)."""
    before = {pid: _policy(pid) for pid in unbound_workers()}
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: nobody, its stderr into the pipe
        code = 70
        try:
            os.setgid(65534)
            os.setuid(65534)
            os.dup2(write, 2)
            sys.stderr = os.fdopen(2, "w", closefd=False)
            code = main(["--seconds", "1"])
            sys.stderr.flush()
        finally:
            os._exit(code)
    os.close(write)
    with os.fdopen(read) as f:
        said = f.read()
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 2, said
    assert "cannot be given SCHED_FIFO here" in said and "root" in said, said
    assert "Traceback" not in said
    after = {pid: _policy(pid) for pid in before}
    assert all(after[pid] == before[pid] for pid in before if after[pid] is not None)


def test_the_command_refuses_a_bad_priority() -> None:
    run = subprocess.run([sys.executable, "-m", "server.control.tty_workers", "--priority",
                          "0", "--seconds", "0"], cwd=REPO, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "priority: 0 is outside" in run.stderr, run
    assert "Traceback" not in run.stderr


@pytest.mark.skipif(not ROOT, reason="setting a kernel thread's policy needs root")
def test_the_command_raises_them_for_its_time_and_puts_them_back() -> None:
    before = {pid: _policy(pid) for pid in unbound_workers()}
    run = subprocess.run([sys.executable, "-m", "server.control.tty_workers", "--seconds",
                          "0.5"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run
    assert "SCHED_FIFO priority 12" in run.stdout and "former priority is back" in run.stdout
    after = {pid: _policy(pid) for pid in before}
    assert all(after[pid] == before[pid] for pid in before if after[pid] is not None)
