"""docker-compose: the image, the compose file and the entry point, and the whole system in two
containers where a Docker engine runs or can be started.

The end-to-end test builds the image as a user without a registry would
(``scripts/build_image.py --local-base``: a Debian base made by debootstrap, the wheelhouse
made by pip; both cached between runs), brings up docker-compose.yml as it is, with a fresh
token in the environment and the Avatar on a free port of the host's loopback, and judges the
outcome as ``make demo`` does: from the contact events the Avatar recorded, a parry, then a hit
on the body. The brain's figures are copied out of its container.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import secrets
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import httpx
import pytest
import yaml

from brain.run import judge
from protocol.messages import ContactEvent
from tests.conftest import REPO
from tests.e2e.docker_engine import NoEngine, compose_command, docker_engine
from tests.e2e.test_end_to_end import _free_port

TOKEN_REF = "${AVATAR_TOKEN:?"


def _compose() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def _entrypoint() -> ModuleType:
    spec = importlib.util.spec_from_file_location("docker_entrypoint",
                                                  REPO / "scripts" / "docker-entrypoint.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# --- the files, without an engine ---

def test_compose_file_names_services_healthcheck_and_commands() -> None:
    services = _compose()["services"]
    assert set(services) == {"avatar", "brain"}
    avatar, brain = services["avatar"], services["brain"]
    for s in (avatar, brain):
        assert s["build"] == "." and s["network_mode"] == "host"
    assert avatar["command"][0] == "avatar-server"
    # the Avatar listens on the host's loopback only
    assert avatar["command"][avatar["command"].index("--host") + 1] == "127.0.0.1"
    assert "/v1/health" in " ".join(avatar["healthcheck"]["test"])
    assert brain["healthcheck"] == {"disable": True}
    assert brain["depends_on"] == {"avatar": {"condition": "service_healthy"}}
    assert brain["command"][:3] == ["brain", "run", "config/scenarios/parry-riposte.yaml"]
    assert brain["command"][brain["command"].index("--avatar") + 1].startswith(
        "http://127.0.0.1:")


def test_compose_file_has_no_token_of_its_own_and_none_on_a_command_line() -> None:
    """The token comes from the environment, with no default (compose refuses to start without
    it); no command carries it (a command line is visible to every user through ps)."""
    text = (REPO / "docker-compose.yml").read_text()
    assert "compose-demo-token" not in text
    services = _compose()["services"]
    for name, s in services.items():
        assert s["environment"]["AVATAR_TOKEN"].startswith(TOKEN_REF), name
        assert not any("token" in str(a).lower() for a in s["command"]), name
    # every reference to the variable is a required one: no `${AVATAR_TOKEN:-default}`
    refs = re.findall(r"\$\{AVATAR_TOKEN[^}]*\}", text)
    assert refs and all(r.startswith(TOKEN_REF) for r in refs), refs


def test_dockerfile_public_base_wheelhouse_non_root_healthcheck() -> None:
    lines = [ln.strip() for ln in (REPO / "Dockerfile").read_text().splitlines()]
    assert "ARG BASE=python:3.11-slim" in lines
    assert lines.count("FROM ${BASE}") == 1 and "FROM ${BASE} AS deps" in lines
    installs = [ln for ln in lines if "pip install" in ln]
    assert installs and all("--no-index" in ln for ln in installs)  # the wheelhouse only
    users = [ln.split()[1] for ln in lines if ln.startswith("USER ")]
    assert users and users[-1] not in ("root", "0") and not users[-1].startswith("0:")
    assert any(ln.startswith("HEALTHCHECK") for ln in lines)
    assert any(ln.startswith("ENTRYPOINT") and "docker-entrypoint.py" in ln for ln in lines)
    # the kernels are compiled at build time by the user the containers run as (its cache)
    last_user = max(i for i, ln in enumerate(lines) if ln.startswith("USER "))
    assert any(ln == "RUN python /app/warm_kernels.py" for ln in lines[last_user:])


def test_dockerignore_sends_the_wheelhouse_and_the_sources_only() -> None:
    rules = [ln for ln in (REPO / ".dockerignore").read_text().splitlines()
             if ln and not ln.startswith("#")]
    assert rules[0] == "*"
    for needed in ("build/wheels", "pyproject.toml", "README.md", "protocol", "server", "brain",
                   "config", "scripts/docker-entrypoint.py", "scripts/warm_kernels.py"):
        assert "!" + needed in rules, needed


def test_entrypoint_token_from_env_or_file(tmp_path: Path) -> None:
    ep = _entrypoint()
    assert ep.resolve_token({}) is None
    assert ep.resolve_token({"AVATAR_TOKEN": "abc"}) == "abc"
    f = tmp_path / "token"
    f.write_text("  s3cret\n")
    assert ep.resolve_token({"AVATAR_TOKEN_FILE": str(f)}) == "s3cret"
    assert ep.resolve_token({"AVATAR_TOKEN_FILE": str(f), "AVATAR_TOKEN": "s3cret"}) == "s3cret"
    with pytest.raises(ep.TokenError, match="different tokens"):
        ep.resolve_token({"AVATAR_TOKEN_FILE": str(f), "AVATAR_TOKEN": "other"})
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ep.TokenError, match="is empty"):
        ep.resolve_token({"AVATAR_TOKEN_FILE": str(tmp_path / "empty")})
    with pytest.raises(ep.TokenError, match="cannot read"):
        ep.resolve_token({"AVATAR_TOKEN_FILE": str(tmp_path / "missing")})


def test_entrypoint_gives_the_token_to_the_commands_that_talk_to_the_avatar() -> None:
    ep = _entrypoint()
    run = ["run", "s.yaml", "--avatar", "http://127.0.0.1:1"]
    assert ep.brain_argv(run, "tok") == [*run, "--token=tok"]
    assert ep.brain_argv(run, None) == run
    assert ep.brain_argv([*run, "--token", "mine"], "tok") == [*run, "--token", "mine"]
    assert ep.brain_argv([*run, "--token=mine"], "tok") == [*run, "--token=mine"]
    assert ep.brain_argv(["strategy", "s.yaml"], "tok") == ["strategy", "s.yaml"]
    fence = ["fence", "--avatar", "http://127.0.0.1:1"]
    assert ep.brain_argv(fence, "tok") == [*fence, "--token=tok"]
    # a token may begin with "-" (token_urlsafe does, 1 in 64): the brain still reads it as
    # the token (as "--token", "-x…" it was an option, and compose's brain exited 2 in a CI
    # run of 17 Dec 2026)
    from brain.cli import build_parser

    for argv in (run, fence):
        assert build_parser().parse_args(ep.brain_argv(argv, "-Xy_z")).token == "-Xy_z"


def test_entrypoint_bad_token_file_is_a_message(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, str(REPO / "scripts" / "docker-entrypoint.py"),
                          "brain", "--help"], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "AVATAR_TOKEN_FILE": str(tmp_path / "none")})
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert "docker-entrypoint: error: $AVATAR_TOKEN_FILE: cannot read" in res.stderr


# --- the whole system in containers ---

@pytest.fixture(scope="module")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    log = tmp_path_factory.mktemp("dockerd") / "dockerd.log"
    try:
        with docker_engine(log):
            yield
    except NoEngine as err:
        pytest.skip(str(err))


def _docker(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.docker
@pytest.mark.slow
def test_compose_up_runs_the_parry_riposte(engine: None, tmp_path: Path) -> None:
    compose = compose_command()
    if compose is None:
        pytest.skip("neither `docker compose` nor docker-compose is installed "
                    "(scripts/ensure-docker.sh installs docker-compose as root)")
    image = "fencing-avatar:compose-test"
    base = os.environ.get("FENCING_AVATAR_BASE")  # a registry's image, where one is reachable
    build = subprocess.run([sys.executable, str(REPO / "scripts" / "build_image.py"),
                            "--tag", image, *(["--base", base] if base else ["--local-base"])],
                           capture_output=True, text=True, timeout=1800)
    print(build.stderr)  # the steps' times, for the log of a failing run
    assert build.returncode == 0, build.stderr[-4000:]

    token = secrets.token_urlsafe(24)
    port = _free_port()
    project = f"fencing-avatar-test-{os.getpid()}"
    env = {**os.environ, "AVATAR_TOKEN": token, "AVATAR_PORT": str(port),
           "FENCING_AVATAR_IMAGE": image, "COMPOSE_PROJECT_NAME": project}
    cmd = [*compose, "-f", str(REPO / "docker-compose.yml")]
    try:
        # up -d returns once the Avatar is healthy and the brain has started
        up = subprocess.run([*cmd, "up", "-d", "--no-build"], env=env, capture_output=True,
                            text=True, timeout=300)
        assert up.returncode == 0, up.stdout + up.stderr
        ids = {}
        for service in ("avatar", "brain"):
            ps = subprocess.run([*cmd, "ps", "-q", service], env=env, capture_output=True,
                                text=True, timeout=60)
            ids[service] = ps.stdout.strip()
            assert ids[service], (service, ps.stdout + ps.stderr)
        status = _docker("wait", ids["brain"], timeout=900)
        logs = _docker("logs", ids["brain"])
        out = logs.stdout + logs.stderr
        assert status.stdout.strip() == "0", out[-4000:]
        assert "parry at t =" in out and "hit at height" in out
        assert "the planned parry and riposte happened in the simulation" in out

        # the Avatar's own record of the contacts, read from the host over loopback
        url = f"http://127.0.0.1:{port}/v1"
        events = [ContactEvent.model_validate(e)
                  for e in httpx.get(url + "/events", timeout=10).json()]
        ok, parry, hit, problems = judge(events)
        assert ok, problems
        assert parry is not None and hit is not None and parry.seq < hit.seq
        assert hit.object == "body" and hit.lethality is not None and 0 < hit.lethality <= 1
        # a command without the token is refused: the Avatar asks for the one compose gave
        assert httpx.put(url + "/joints/wrist", json={"position_rad": 0.1},
                         timeout=10).status_code == 401
        assert httpx.put(url + "/joints/wrist", json={"position_rad": 0.1}, timeout=10,
                         headers={"Authorization": f"Bearer {token}"}).status_code == 202

        # both containers as the image's user, the Avatar healthy, no token on a command line
        health = _docker("inspect", "-f", "{{.State.Health.Status}}", ids["avatar"])
        assert health.stdout.strip() == "healthy", health.stdout + health.stderr
        uid = _docker("exec", ids["avatar"], "id", "-u")
        assert uid.returncode == 0 and uid.stdout.strip() not in ("", "0"), uid.stderr
        for service, cid in ids.items():
            info = json.loads(_docker("inspect", cid).stdout)[0]
            assert info["Config"]["User"] not in ("", "root", "0"), service
            argv = [info["Path"], *info["Args"]]
            assert token not in " ".join(argv), service
        top = _docker("top", ids["avatar"], "-o", "pid,args")
        assert top.returncode == 0 and "avatar-server" in top.stdout, top.stderr
        assert token not in top.stdout

        # the brain's figures, copied out of its container
        copied = _docker("cp", f"{ids['brain']}:/app/out", str(tmp_path / "out"))
        assert copied.returncode == 0, copied.stderr
        for name in ("strategy-maps.png", "strategy-fitness.png", "strategy-semantics.png",
                     "chain.gif"):
            assert (tmp_path / "out" / name).stat().st_size > 5_000, name
        outcome = json.loads((tmp_path / "out" / "outcome.json").read_text())
        assert outcome["outcome"]["ok"] is True
        assert [e["seq"] for e in outcome["outcome"]["events"]] == [e.seq for e in events]
    finally:
        subprocess.run([*cmd, "down", "--remove-orphans"], env=env, capture_output=True,
                       timeout=300)
        # an earlier build of the test's image, left without a name by this one
        _docker("image", "prune", "-f", "--filter", "label=org.fencing-avatar.image=1")
