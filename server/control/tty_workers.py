"""The kernel's tty workers at a real-time priority (issue 17, robot mode on a loaded machine).

The bytes a serial port receives (a USB adapter's: FTDI, U2D2, USB2AX; and the servo
emulator's pseudo-terminal's alike) reach the process that reads them through the kernel's tty
layer: the driver pushes them into a buffer, and a kernel worker (``flush_to_ldisc``, on the unbound
workqueue: the threads named ``kworker/uN:M``) moves them on to the reader. Those workers run
at the ordinary priority. With the web side saturated both cores are busy, the worker waits
for one (``perf sched`` saw up to 9.3 ms), and the control loop, waiting for its servos'
status packets at ``SCHED_FIFO``, waits for the worker: the period's p99 missed by 0.1–1 ms
and some ticks took 100–350 ms (docs/controller.md).

:class:`RealtimeTtyWorkers` raises those workers to ``SCHED_FIFO`` (default priority 12: above
the control loop's 10, so the bytes the loop waits for do not wait behind ordinary work) while it is
entered, and puts back the policy each one had when it leaves. The pool makes and retires
workers as it likes, so a thread rescans it every :data:`RESCAN_S`. Everything on that
workqueue runs at the priority, not only the tty's work: that is why it is opt-in, and off
in the Avatar. Run it beside the Avatar, as root, for as long as the robot runs::

    sudo .venv/bin/python -m server.control.tty_workers --priority 12

``bench/bench_loop.py`` measures robot mode with and without it in the same run. On a
real-time kernel (PREEMPT_RT) the same holds for the USB controller's interrupt thread, which
the operating system's tools (``chrt``) set.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

DEFAULT_PRIORITY = 12
"""Above the control loop's ``SCHED_FIFO`` 10 (``server.control.loop``), below the bench's
servo emulator's 20."""

RESCAN_S = 0.2
"""How often the worker pool is scanned for new workers, s."""

PREFIX = "kworker/u"
"""The unbound workqueue's workers (``flush_to_ldisc`` runs there)."""


def unbound_workers(proc: Path = Path("/proc")) -> list[int]:
    """The pids of the unbound workqueue's kernel workers now (``comm`` starts with
    ``kworker/u``); ``[]`` where there is no ``/proc``."""
    found = []
    try:
        entries = list(proc.iterdir())
    except OSError:
        return []
    for entry in entries:
        if not entry.name.isdigit():
            continue
        try:
            comm = (entry / "comm").read_text(encoding="utf-8", errors="replace")
        except OSError:  # gone since the listing
            continue
        if comm.startswith(PREFIX):
            found.append(int(entry.name))
    return sorted(found)


class RealtimeTtyWorkers:
    """While entered, the unbound kernel workers run at ``SCHED_FIFO`` ``priority``; on leaving,
    each one raised gets its former policy and priority back. Entering raises
    :class:`PermissionError` (with what to do) where the system refuses it: not root, no
    ``CAP_SYS_NICE``. ``granted`` says what it did, in words."""

    def __init__(self, priority: int = DEFAULT_PRIORITY, proc: Path = Path("/proc")) -> None:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= priority <= hi:
            raise ValueError(f"priority: {priority} is outside SCHED_FIFO's {lo}–{hi}")
        self.priority = priority
        self._proc = proc
        self._former: dict[int, tuple[int, int]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def raised(self) -> int:
        """How many workers have been raised so far (some may have been retired since)."""
        return len(self._former)

    @property
    def granted(self) -> str:
        return (f"the kernel's unbound workers (the tty layer's) at SCHED_FIFO priority "
                f"{self.priority}")

    def scan(self) -> int:
        """Raise the workers not raised yet; how many it raised now."""
        new = 0
        param = os.sched_param(self.priority)
        for pid in unbound_workers(self._proc):
            with self._lock:
                if pid in self._former:
                    continue
                try:
                    former = (os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority)
                    os.sched_setscheduler(pid, os.SCHED_FIFO, param)
                except ProcessLookupError:  # retired since the scan
                    continue
                self._former[pid] = former
                new += 1
        return new

    def restore(self) -> None:
        """Put back each raised worker's former policy (those still alive)."""
        with self._lock:
            for pid, (policy, prio) in self._former.items():
                with contextlib.suppress(ProcessLookupError):
                    os.sched_setscheduler(pid, policy, os.sched_param(prio))
            self._former.clear()

    def __enter__(self) -> RealtimeTtyWorkers:
        try:
            self.scan()
        except PermissionError as err:
            self.restore()
            raise PermissionError(
                f"the kernel's workers cannot be given SCHED_FIFO here ({err.strerror}): run as "
                "root, or with CAP_SYS_NICE") from None
        self._stop.clear()
        self._thread = threading.Thread(target=self._rescan, name="tty-workers", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.restore()

    def _rescan(self) -> None:
        while not self._stop.wait(RESCAN_S):
            with contextlib.suppress(OSError):
                self.scan()


@contextlib.contextmanager
def realtime_tty_workers(priority: int | None) -> Iterator[str]:
    """:class:`RealtimeTtyWorkers` at ``priority`` (``None``: nothing done); yields what was
    done, in words, or why not (a refusal is not an error here: the bench says so and goes
    on)."""
    if priority is None:
        yield "the kernel's workers at their default priority"
        return
    try:
        workers = RealtimeTtyWorkers(priority)
        workers.__enter__()
    except (PermissionError, ValueError) as err:
        yield f"the kernel's workers at their default priority ({err})"
        return
    try:
        yield workers.granted
    finally:
        workers.__exit__()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m server.control.tty_workers",
        description="Keep the kernel's tty workers (the unbound workqueue's) at SCHED_FIFO "
        "while this runs, beside the Avatar in robot mode; their former priority back on "
        "exit (Ctrl-C, SIGTERM).")
    p.add_argument("--priority", type=int, default=DEFAULT_PRIORITY,
                   help=f"SCHED_FIFO priority (default {DEFAULT_PRIORITY}: above the control "
                   "loop's 10)")
    p.add_argument("--seconds", type=float, default=None,
                   help="leave after this long (default: until stopped)")
    args = p.parse_args(argv)
    if args.seconds is not None and args.seconds < 0:
        p.error(f"--seconds: {args.seconds} is negative")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with RealtimeTtyWorkers(args.priority) as workers:
            until = "until stopped" if args.seconds is None else f"for {args.seconds:g} s"
            print(f"{workers.granted}: {workers.raised} now; rescanned every {RESCAN_S} s "
                  f"{until}", flush=True)
            stop.wait(args.seconds)
    except (PermissionError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("their former priority is back", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
