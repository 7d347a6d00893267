"""`make demo`: the Avatar in virtual mode, and the brain planning and executing the
parry–riposte on it (the paper's validation in virtual reality, Figure 6A).

1. starts `avatar-server` (config/virtual.toml) in the background on a free port;
2. waits for /v1/health;
3. runs `brain run config/scenarios/parry-riposte.yaml`, which plans the strategy over every
   parry of D1, streams the chosen chain to the Avatar and judges the outcome by the contacts
   PyBullet reports; the figures, the animation and outcome.json go to out/;
4. stops the server — also when a step fails.

The exit status is the brain's: 0 only when the planned parry and hit happened.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
OUT = REPO / "out"
SCENARIO = REPO / "config" / "scenarios" / "parry-riposte.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_healthy(url: str, proc: subprocess.Popen[bytes], timeout_s: float = 90) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"avatar-server exited with status {proc.returncode}; "
                               f"see {OUT / 'avatar.log'}")
        try:
            if httpx.get(url + "/v1/health", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"avatar-server did not answer /v1/health within {timeout_s} s")


def main() -> int:
    OUT.mkdir(exist_ok=True)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = (OUT / "avatar.log").open("wb")
    print(f"demo: starting the Avatar (virtual mode) on {url}; its log is {OUT / 'avatar.log'}")
    server = subprocess.Popen([str(BIN / "avatar-server"), "--settings",
                               str(REPO / "config" / "virtual.toml"), "--port", str(port)],
                              cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_healthy(url, server)
        print(f"demo: the Avatar is up; the live page is {url}/")
        print("demo: the brain plans the parry-riposte over every parry of D1 "
              "(about a minute on two cores) and executes it")
        brain = subprocess.run([str(BIN / "brain"), "run", str(SCENARIO), "--avatar", url,
                                "--out", str(OUT)], cwd=REPO)
        status = brain.returncode
        print(f"demo: figures, animation and outcome in {OUT}/ "
              "(strategy-*.png, chain.gif, outcome.json)")
        return status
    except RuntimeError as err:
        print(f"demo: error: {err}", file=sys.stderr)
        return 1
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        log.close()
        print("demo: the Avatar has stopped")


if __name__ == "__main__":
    sys.exit(main())
