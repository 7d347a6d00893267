"""docker-compose: the file names the two services, the healthcheck and the commands; where a
Docker engine runs, the whole system comes up and the brain's outcome is the exit status."""

from __future__ import annotations

import shutil
import subprocess

import pytest
import yaml

from tests.conftest import REPO


def _compose() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def test_compose_file_names_services_healthcheck_and_commands() -> None:
    services = _compose()["services"]
    assert set(services) == {"avatar", "brain"}
    avatar, brain = services["avatar"], services["brain"]
    assert avatar["build"] == "." and brain["build"] == "."
    assert avatar["command"][0] == "avatar-server"
    assert "/v1/health" in " ".join(avatar["healthcheck"]["test"])
    assert brain["depends_on"] == {"avatar": {"condition": "service_healthy"}}
    assert brain["command"][:3] == ["brain", "run", "config/scenarios/parry-riposte.yaml"]
    assert "http://avatar:8000" in brain["command"]
    dockerfile = (REPO / "Dockerfile").read_text()
    assert dockerfile.startswith("# One image") and "FROM python:3.11" in dockerfile


def _docker_engine() -> str | None:
    """None when `docker compose` can run here, else the reason it cannot."""
    if shutil.which("docker") is None:
        return "no docker client on this machine"
    info = subprocess.run(["docker", "info"], capture_output=True, text=True, timeout=30)
    if info.returncode != 0:
        return "no Docker engine running (docker info failed)"
    ver = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30)
    if ver.returncode != 0:
        return "the docker compose plugin is missing"
    return None


@pytest.mark.docker
@pytest.mark.slow
def test_compose_up_runs_the_parry_riposte() -> None:
    reason = _docker_engine()
    if reason is not None:
        pytest.skip(reason)
    try:
        res = subprocess.run(
            ["docker", "compose", "up", "--build", "--abort-on-container-exit",
             "--exit-code-from", "brain"], cwd=REPO, capture_output=True, text=True,
            timeout=1800)
        assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
        assert "parry at t =" in res.stdout and "hit at height" in res.stdout
    finally:
        subprocess.run(["docker", "compose", "down", "--volumes"], cwd=REPO,
                       capture_output=True, timeout=300)
