"""`brain fence` as a real process for the end-to-end tests that play its opponent
(`test_live_bouts.py`, `test_page.py`): its stderr read on a thread of its own, so that the
test knows when each bout is on guard and watching, and has the last lines to show when
something goes wrong."""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from tests.conftest import REPO
from tests.e2e.test_end_to_end import BIN


class FenceProcess:
    """A running ``brain fence --avatar URL ARGS``; its stdout is the bouts' reports."""

    def __init__(self, url: str, args: Sequence[str]) -> None:
        self.proc = subprocess.Popen(
            [str(BIN / "brain"), "fence", "--avatar", url, *args], cwd=REPO,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.err: list[str] = []
        self._watching = threading.Semaphore(0)
        self._reader = threading.Thread(target=self._read_err, daemon=True)
        self._reader.start()

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.err.append(line)
            if "on guard, watching" in line:
                self._watching.release()

    def wait_watching(self, timeout_s: float) -> bool:
        """Until the next bout is on guard and watching (a line on stderr); False if not
        within ``timeout_s``."""
        return self._watching.acquire(timeout=timeout_s)

    def err_tail(self, n: int = 20) -> str:
        return "".join(self.err[-n:])

    def report_line(self) -> str:
        """The next bout's report (one JSON line with ``--json``); '' once stdout has closed."""
        assert self.proc.stdout is not None
        return self.proc.stdout.readline()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=5)
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()


@contextmanager
def brain_fence(url: str, *args: str) -> Iterator[FenceProcess]:
    """``brain fence`` against ``url``, killed on the way out if it has not ended."""
    fence = FenceProcess(url, args)
    try:
        yield fence
    finally:
        fence.close()
