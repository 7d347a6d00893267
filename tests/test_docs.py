"""Every command in the docs is run by a test, and the docs build (README.md, docs/*.md).

The shell commands of the ```sh blocks of the README and of whatever ``docs/*.md`` pages exist
are extracted. Each one must be either run here — the cheap ones (``CHEAP``), the Avatar
started on a free port (``SERVE``), each page's curl session against a fresh Avatar — or listed
in ``COVERED`` with the existing test that runs it (end-to-end runs, planning, hardware). A new
command that is neither fails ``test_every_command_is_run_or_mapped``; an entry of ``COVERED``
that no page uses any more, or that names a test that does not exist, fails too.

Besides: ``mkdocs build --strict`` passes (and fails on a broken link), ``docs/openapi.json`` is
the schema of the code, the route tables name exactly the Avatar's routes, the README's links
lead to files, and the README is a front door (``make demo`` and ``make test``, ≤ 200 lines).
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from tests.conftest import REPO

BIN = Path(sys.executable).parent
README = REPO / "README.md"
DOCS = REPO / "docs"

# Placeholders the pages write in capitals, and the example each stands for when a command runs.
PLACEHOLDERS = {"FILE": "config/virtual.toml", "SCENARIO": "config/scenarios/parry-riposte.yaml"}

E2E = "tests/e2e/test_end_to_end.py"
# docs/planning.md: the CLI's options, run in-process by the planning tests
PLANNING = "tests/brain/test_planning.py::test_the_cli_options_reach_the_library"
PLANNING_COMMANDS = (
    ".venv/bin/brain -v strategy config/scenarios/parry-riposte.yaml --require IL --r 16 --k 16 "
    "--sample 12 --json",
    ".venv/bin/brain strategy config/scenarios/static-target.yaml --steps 1 --solver wave --r 8 "
    "--k 8 --json",
    ".venv/bin/brain memory learn config/scenarios/parry-riposte.yaml --r 16 --k 16 --sample 12 "
    "--db out/memory.db --json",
    ".venv/bin/brain memory recall parry-riposte --attributes IV --db out/memory.db "
    "--out out/iv.json --json",
)
# docs/compose.md: what the compose test does, step by step (build_image, up, cp, down)
COMPOSE = "tests/e2e/test_compose.py::test_compose_up_runs_the_parry_riposte"
COMPOSE_COMMANDS = (
    "make .venv/.installed-stamp",
    ".venv/bin/python scripts/build_image.py",
    ".venv/bin/python scripts/build_image.py --local-base",
    "export AVATAR_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(24))')",
    "docker compose up --abort-on-container-exit --exit-code-from brain",
    "docker compose cp brain:/app/out ./out",
    "docker compose down",
)
# command (whitespace collapsed, comment dropped) -> the existing tests that run it, or why
# none can ("hardware: ..."). Keep it small: whatever is cheap is run here instead.
COVERED: dict[str, tuple[str, ...]] = {
    "make demo": (  # scripts/demo.py: avatar-server, then brain run parry-riposte on it
        f"{E2E}::test_brain_plans_and_the_avatar_parries_then_hits",),
    "make test": (".ci/run",),
    ".venv/bin/brain run config/scenarios/parry-riposte.yaml --avatar http://127.0.0.1:8000 "
    "--out out/": (f"{E2E}::test_brain_plans_and_the_avatar_parries_then_hits",),
    ".venv/bin/brain run config/scenarios/advance-riposte.yaml --avatar http://127.0.0.1:8000": (
        f"{E2E}::test_the_brain_advances_through_the_parry_and_the_riposte_hits",),
    ".venv/bin/brain run config/scenarios/renewed-attack.yaml --steps 3 --beam 2 "
    "--avatar http://127.0.0.1:8000": (
        "tests/e2e/test_chain_on_avatar.py::test_two_parries_then_the_riposte_happen_on_the_avatar",
    ),
    ".venv/bin/brain strategy config/scenarios/parry-riposte.yaml --preset opening --out out/": (
        "tests/brain/test_cli_strategy.py::test_strategy_json_and_figures",),
    ".venv/bin/brain strategy SCENARIO --motivation imm=1,let=0.5,ver=0 --json": (
        "tests/brain/test_cli_strategy.py::test_strategy_json_and_figures",
        "tests/brain/test_strategy.py::test_another_motivation_chooses_among_its_attributes",
        "tests/brain/test_fitness.py::test_parse_motivation"),
    ".venv/bin/brain strategy config/scenarios/static-target.yaml --steps 1": (
        "tests/brain/test_cli_strategy.py::test_strategy_direct_attack",),
    ".venv/bin/brain strategy config/scenarios/renewed-attack.yaml --steps 3 --beam 2": (
        "tests/brain/test_chains.py",
                    "tests/e2e/test_chain_on_avatar.py::"
                    "test_two_parries_then_the_riposte_happen_on_the_avatar"),
    ".venv/bin/brain memory learn config/scenarios/parry-riposte.yaml --db out/memory.db": (
        "tests/brain/test_cli_strategy.py::test_memory_learn_then_recall",),
    ".venv/bin/brain memory recall parry-riposte --attributes IV --db out/memory.db "
    "--out out/iv.json": ("tests/brain/test_cli_strategy.py::test_memory_learn_then_recall",),
    # numba compiles the solver on a cold cache (minutes): run by the CLI tests, warm
    ".venv/bin/brain gcm config/scenarios/empty.yaml --r 16 --k 16": (
        "tests/brain/test_cli_gcm.py::test_gcm_prints_a_summary_and_saves_the_map",),
    ".venv/bin/brain gcm SCENARIO --solver wave --json --save map.npz --plot out/": (
        "tests/brain/test_cli_gcm.py::test_gcm_json_and_figures",
        "tests/brain/test_cli_gcm.py::test_gcm_prints_a_summary_and_saves_the_map"),
    ".venv/bin/brain scene config/scenarios/parry-riposte.yaml --out out/scene --times 0.25 0.45 "
    "0.6": ("tests/test_cli.py::test_brain_scene_draws_the_workspace_and_the_hand_space",),
    ".venv/bin/avatar-server --settings config/poppy-torso.toml": (  # on the emulated bus
        "tests/server/test_cli.py::test_avatar_server_in_robot_mode_serves_the_emulated_arm",),
    ".venv/bin/python -m pytest -s tests/server/test_fuzz.py tests/server/test_load.py "
    "tests/server/test_streams.py -k \"schema or load or killed\"": (
        "tests/server/test_fuzz.py", "tests/server/test_load.py", "tests/server/test_streams.py"),
    # docs/robot-mode.md: the kernel's tty workers at SCHED_FIFO (runs until stopped)
    "sudo .venv/bin/python -m server.control.tty_workers --priority 12": (
        "tests/server/test_tty_workers.py::"
        "test_the_command_raises_them_for_its_time_and_puts_them_back",),
    # docs/load.md (issue 18 item 9)
    ".venv/bin/pytest tests/server/test_read_load.py -s -p no:cacheprovider": (
        "tests/server/test_read_load.py",),
    ".venv/bin/python -m bench.bench_loop --modes virtual --flood --seconds 6": (
        "tests/test_bench_smoke.py::test_bench_loop_prints_the_read_flood_phase",),
    # docs/memory.md: families (issue 20); planning 200 situations takes hours
    ".venv/bin/brain memory learn-family config/families/arcs-and-thrusts.yaml --n 200 "
    "--db out/family.db": ("tests/brain/test_families.py::"
                           "test_learn_family_on_processes_resumes_after_a_kill",),
    ".venv/bin/brain memory learn-family config/families/arcs-and-thrusts.yaml --n 200 "
    "--db out/family.db --resume": ("tests/brain/test_families.py::"
                                    "test_learn_family_on_processes_resumes_after_a_kill",),
    ".venv/bin/brain memory recall --situation config/scenarios/parry-riposte.yaml "
    "--attributes I --db out/family.db": (
        "tests/brain/test_families.py::test_recall_by_similarity_retimes_the_chain_to_a_later_attack",),
    # docs/memory.md: the memory as brain fence's reflex (learning 80 live situations: ~30 min)
    ".venv/bin/brain memory learn-family config/families/arcs-and-thrusts.yaml --n 80 --live "
    "--db out/live.db": ("tests/brain/test_reflex.py::"
                         "test_learning_live_and_fencing_from_memory_on_the_command_line",),
    ".venv/bin/brain fence --avatar http://127.0.0.1:8000 --memory out/live.db --bouts 20": (
        "tests/brain/test_reflex.py::"
        "test_a_live_bout_streams_the_recalled_chain_and_it_happens_in_pybullet",
        "tests/brain/test_reflex.py::"
        "test_learning_live_and_fencing_from_memory_on_the_command_line"),
    ".venv/bin/brain memory recall --situation bout.jsonl --attributes I --db out/live.db": (
        "tests/brain/test_reflex.py::test_recall_from_a_recorded_motion_on_the_command_line",),
    "BENCH_REFLEX_DB=out/live.db .venv/bin/python -m bench.bench_reflex": (
        "tests/test_bench_smoke.py::test_bench_reflex_prints_both_beside_each_other",),
    # the held-out part of bench_memory (minutes): evaluate_recall, tested on a small family
    "BENCH_RECALL_N=24 BENCH_RECALL_M=8 BENCH_RECALL_R=12 .venv/bin/python -m bench.bench_memory": (
        "tests/brain/test_families.py::test_held_out_recall_counts_only_chains_that_execute",),
    # writes docs/openapi.json: what test_openapi_json_is_current compares, without writing
    ".venv/bin/python scripts/write_openapi.py": (
        "tests/test_docs.py::test_openapi_json_is_current",),
    "AVATAR_DXL_SETTINGS=config/poppy-torso.toml .venv/bin/pytest -m hardware "
    "tests/server/test_dynamixel_hardware.py": ("tests/server/test_dynamixel_hardware.py",),
    # docs/planning.md's and docs/compose.md's commands, mapped (see PLANNING and COMPOSE)
    **{c: (PLANNING,) for c in PLANNING_COMMANDS},
    **{c: (COMPOSE,) for c in COMPOSE_COMMANDS},
    "cat /sys/bus/usb-serial/devices/ttyUSB0/latency_timer": (
        "hardware: reads the FTDI latency timer of a plugged-in U2D2",),
    "echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer": (
        "hardware: sets the FTDI latency timer of a plugged-in U2D2",),
}

# Run here as written (placeholders replaced), each expected to exit 0 within the timeout.
CHEAP = (
    re.compile(r"\.venv/bin/brain limb( \S+)+"),
    re.compile(r"\.venv/bin/(brain|avatar-server) --help"),
    re.compile(r"\.venv/bin/brain --version"),
    re.compile(r"\.venv/bin/avatar-server( \S+)* --check( \S+)*"),
)
# The Avatar in virtual mode, started here on a free port (``--port`` appended) and stopped.
SERVE = re.compile(r"(AVATAR_TOKEN=\S+ )?\.venv/bin/avatar-server"
                   r"( --settings config/virtual\.toml)?( --host \S+)?( --port \d+)?")
CURL = re.compile(r"curl .*")


@dataclass(frozen=True)
class Command:
    """One shell command of a page: ``text`` as written (continuations joined), ``key`` with the
    comment dropped and whitespace collapsed, ``comment`` the text after ``#``."""

    page: str
    line: int
    text: str
    key: str
    comment: str


def pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def _split_comment(logical: str) -> tuple[str, str]:
    """The command and its trailing comment: the first ``#`` outside quotes after a blank."""
    quote = ""
    for i, ch in enumerate(logical):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or logical[i - 1].isspace()):
            return logical[:i], logical[i + 1:].strip()
    return logical, ""


def _complete(logical: str) -> bool:
    if logical.rstrip().endswith("\\"):
        return False
    try:
        shlex.split(logical, comments=True)
    except ValueError:  # an open quote: the command goes on on the next line
        return False
    return True


def commands_of(path: Path, name: str | None = None) -> list[Command]:
    """The commands of the ```sh blocks of one page, in order; ``name``: the page's, for
    messages (default: its path in the repository)."""
    out: list[Command] = []
    lines = path.read_text(encoding="utf-8").splitlines()
    name = name or str(path.relative_to(REPO))
    in_sh, start, buf = False, 0, ""
    for n, line in enumerate(lines, 1):
        stripped = line.strip()
        if not in_sh:
            in_sh = stripped == "```sh"
            continue
        if stripped == "```":
            assert not buf, f"{name}:{start}: a command is not finished at the block's end"
            in_sh = False
            continue
        if not buf:
            if not stripped or stripped.startswith("#"):
                continue
            start = n
        buf = f"{buf}\n{line}" if buf else line
        if _complete(buf):
            text = buf.replace("\\\n", " ")
            cmd, comment = _split_comment(text)
            out.append(Command(name, start, text, " ".join(cmd.split()), comment))
            buf = ""
    assert not in_sh, f"{name}: a ```sh block is not closed"
    return out


def all_commands() -> list[Command]:
    return [c for p in pages() for c in commands_of(p)]


def classify(c: Command) -> str:
    if c.key in COVERED:
        return "covered"
    if any(p.fullmatch(c.key) for p in CHEAP):
        return "cheap"
    if SERVE.fullmatch(c.key):
        return "serve"
    if CURL.fullmatch(c.key) and re.search(r"\blocalhost:8000\b", c.key):
        return "curl"
    return "unknown"


def substitute(key: str) -> list[str]:
    return [PLACEHOLDERS.get(w, w) for w in shlex.split(key)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


# ---------------------------------------------------------------- extraction and coverage


def test_extraction_joins_continuations_quotes_and_comments(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("text\n```sh\n# a comment line\nmake demo   # the main job\n"
                    "curl -s -X PUT localhost:8000/v1/x -d '{\"a\": 1,\n     \"b\": 2}'\n"
                    "echo '#not a comment' \\\n    --flag  # done\n```\n```\nnot sh\n```\n")
    cmds = [(c.line, c.key, c.comment) for c in commands_of(page, "page.md")]
    assert cmds == [
        (4, "make demo", "the main job"),
        (5, "curl -s -X PUT localhost:8000/v1/x -d '{\"a\": 1, \"b\": 2}'", ""),
        (7, "echo '#not a comment' --flag", "done"),
    ]


def test_every_command_is_run_or_mapped() -> None:
    unknown = [f"{c.page}:{c.line}: {c.key}" for c in all_commands()
               if classify(c) == "unknown"]
    assert not unknown, ("commands in the docs that no test runs: run each in tests/test_docs.py "
                         "(CHEAP, SERVE, a curl session) or map it in COVERED to the test that "
                         "runs it:\n" + "\n".join(unknown))


def test_the_map_names_existing_tests_and_only_commands_of_the_docs() -> None:
    used = {c.key for c in all_commands()}
    stale = sorted(set(COVERED) - used)
    assert not stale, f"COVERED lists commands no page has any more: {stale}"
    for key, targets in COVERED.items():
        assert targets, key
        for target in targets:
            if target.startswith("hardware: "):
                continue
            if target == ".ci/run":
                assert "make test" in (REPO / ".ci" / "run").read_text(), key
                continue
            file, _, name = target.partition("::")
            path = REPO / file
            assert path.is_file(), f"{key}: {file} does not exist"
            if name:
                assert re.search(rf"^def {re.escape(name)}\(", path.read_text(), re.M), (
                    f"{key}: {file} has no test {name}")


def test_the_readme_is_a_front_door() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    keys = {c.key for c in commands_of(README)}
    assert {"make demo", "make test"} <= keys


def test_links_of_the_readme_and_the_pages_lead_to_files() -> None:
    for page in pages():
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            assert path.exists(), f"{page.relative_to(REPO)}: link to {target}: no such file"


# ---------------------------------------------------------------- the commands, run


@pytest.mark.parametrize("key", sorted({c.key for c in all_commands() if classify(c) == "cheap"}))
def test_cheap_command_runs(key: str) -> None:
    argv = substitute(key)
    assert argv[0].startswith(".venv/bin/")
    argv[0] = str(BIN / argv[0].removeprefix(".venv/bin/"))
    res = subprocess.run(argv, capture_output=True, text=True, cwd=REPO, timeout=120,
                         env={k: v for k, v in os.environ.items() if k != "AVATAR_TOKEN"})
    assert res.returncode == 0, (key, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr


@dataclass
class Avatar:
    url: str
    proc: subprocess.Popen[str]


def start_avatar(key: str) -> Avatar:
    """A serve command of the docs, on a free port instead of the one written."""
    env = {k: v for k, v in os.environ.items() if k != "AVATAR_TOKEN"}
    words = shlex.split(key)
    while "=" in words[0]:
        name, _, value = words.pop(0).partition("=")
        env[name] = value
    if "--port" in words:
        i = words.index("--port")
        del words[i:i + 2]
    port = free_port()
    argv = [str(BIN / words[0].removeprefix(".venv/bin/")), *words[1:], "--port", str(port)]
    proc = subprocess.Popen(argv, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(url + "/v1/health", timeout=1).status_code == 200:
                return Avatar(url, proc)
        except httpx.TransportError:
            pass
        if proc.poll() is not None:
            raise AssertionError(f"{key}: exited {proc.returncode}: {proc.communicate()}")
        assert time.monotonic() < deadline, f"{key}: no /v1/health within 60 s"
        time.sleep(0.1)


def stop_avatar(avatar: Avatar) -> str:
    """Ctrl-C, as the README says: the Avatar halts the arm and exits 0. Returns its stdout."""
    avatar.proc.send_signal(signal.SIGINT)
    out, err = avatar.proc.communicate(timeout=30)
    assert avatar.proc.returncode == 0, err
    return out


SESSION_SERVER = ".venv/bin/avatar-server"  # what each curl session starts, on a free port
AVATAR_URL = re.compile(r"\b(localhost|127\.0\.0\.1):8000\b")


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a page that talk to the Avatar (they name its URL)."""
    blocks = re.findall(r"^```python\n(.*?)^```$", path.read_text(encoding="utf-8"), re.M | re.S)
    return [b for b in blocks if AVATAR_URL.search(b)]


SESSIONS = sorted({c.page for c in all_commands() if classify(c) == "curl"}
                  | {str(p.relative_to(REPO)) for p in pages() if python_blocks(p)})


@pytest.mark.parametrize("key", sorted({c.key for c in all_commands() if classify(c) == "serve"}
                                       - ({SESSION_SERVER} if SESSIONS else set())))
def test_serve_command_serves_and_stops(key: str) -> None:
    """Each way the docs start the Avatar (the plain one: by the curl sessions below)."""
    avatar = start_avatar(key)
    try:
        health = httpx.get(avatar.url + "/v1/health", timeout=5).json()
        assert health["mode"] == "virtual"
        assert "Fencing Avatar" in httpx.get(avatar.url + "/", timeout=5).text
    finally:
        out = stop_avatar(avatar)
    assert "avatar-server: listening on http://" in out


def _settle(url: str) -> None:
    """Wait for the arm to come to rest, as someone typing the session would."""
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        joints = httpx.get(url + "/v1/joints", timeout=5).json()
        joints = joints if isinstance(joints, list) else joints["joints"]
        trajectories = httpx.get(url + "/v1/arm/trajectories", timeout=5).json()
        if (not any(j["moving"] for j in joints)
                and not any(t["state"] == "running" for t in trajectories)):
            return
        time.sleep(0.05)
    raise AssertionError("the arm did not come to rest within 15 s")


@pytest.mark.parametrize("page", SESSIONS)
def test_curl_session_against_a_fresh_avatar(page: str, tmp_path: Path) -> None:
    """A page's curl commands in order against a fresh ``avatar-server``: each answers 2xx, or
    the status its comment begins with and the text after it (``...`` for anything); ``"key":
    "value"`` pairs of a comment are in the answer. Then the page's Python blocks that talk to
    the Avatar, each in a Python of its own: it must exit 0."""
    assert shutil.which("curl"), "the curl sessions need curl"
    cmds = [c for c in commands_of(REPO / page) if classify(c) == "curl"]
    avatar = start_avatar(SESSION_SERVER)
    port = avatar.url.rsplit(":", 1)[1]
    try:
        for c in cmds:
            _settle(avatar.url)
            script = _split_comment(c.text)[0].replace("localhost:8000", f"localhost:{port}")
            script = re.sub(r"^\s*curl ", "curl -w '\\n%{http_code}' ", script)
            res = subprocess.run(["bash", "-c", script], capture_output=True, text=True,
                                 cwd=tmp_path, timeout=30)
            assert res.returncode == 0, (c.key, res.stderr)
            body, _, status = res.stdout.rpartition("\n")
            want = re.match(r"(\d{3})\b\s*(.*)", c.comment)
            where = f"{page}:{c.line}: {c.key}"
            if want:
                assert status == want.group(1), (where, status, body)
                pattern = ".*".join(re.escape(p.strip()) for p in want.group(2).split("..."))
                assert re.search(pattern, body), (where, body)
            else:
                assert status.startswith("2"), (where, status, body)
            for k, v in re.findall(r'"(\w+)": "([^"]*)"', c.comment):
                assert re.search(rf'"{k}"\s*:\s*"{re.escape(v)}"', body), (where, k, v, body)
        for block in python_blocks(REPO / page):
            _settle(avatar.url)
            res = subprocess.run([sys.executable, "-c", AVATAR_URL.sub(f"127.0.0.1:{port}", block)],
                                 capture_output=True, text=True, cwd=tmp_path, timeout=60)
            assert res.returncode == 0, (page, block, res.stdout, res.stderr)
            # what the comments say it prints: {"type": "ack", ...} is printed as a dict
            for k, v in re.findall(r'#.*?"(\w+)": "([^"]*)"', block):
                assert f"'{k}': '{v}'" in res.stdout, (page, k, v, res.stdout)
            assert "'type': 'error'" not in res.stdout, res.stdout
    finally:
        out = stop_avatar(avatar)
    assert "avatar-server: listening on http://" in out


# ---------------------------------------------------------------- the site and the schema


def _mkdocs(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "mkdocs"), "build", "--strict", "--config-file",
                           str(config), "--site-dir", str(site)], capture_output=True,
                          text=True, timeout=120)


def test_mkdocs_build_strict_passes_and_fails_on_a_broken_link(tmp_path: Path) -> None:
    res = _mkdocs(REPO / "mkdocs.yml", tmp_path / "site")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "openapi.json").is_file()
    # the same build with one broken link must fail: strict is on
    copy = tmp_path / "copy"
    shutil.copytree(DOCS, copy / "docs")
    shutil.copy(REPO / "mkdocs.yml", copy / "mkdocs.yml")
    page = copy / "docs" / "index.md"
    page.write_text(page.read_text() + "\n[broken](no-such-page.md)\n")
    res = _mkdocs(copy / "mkdocs.yml", tmp_path / "site2")
    assert res.returncode != 0 and "no-such-page.md" in res.stderr, res.stderr


@functools.cache
def _schema_text() -> str:
    """What scripts/write_openapi.py writes (its ``render()``), computed once."""
    spec = importlib.util.spec_from_file_location("write_openapi",
                                                  REPO / "scripts" / "write_openapi.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    text: str = module.render()
    return text


def test_openapi_json_is_current() -> None:
    committed = (DOCS / "openapi.json").read_text(encoding="utf-8")
    assert committed == _schema_text(), (
        "docs/openapi.json is not the schema of the code: run "
        ".venv/bin/python scripts/write_openapi.py (or make docs) and commit it")


def _app_routes() -> set[tuple[str, str]]:
    """(method, path) of the Avatar's routes: the HTTP ones from its OpenAPI schema, and those the
    schema leaves out (the WebSockets, the page) from the routers of ``server/api/``, mounted as
    ``create_app`` mounts them (under ``API_PREFIX``, the page at the root)."""
    import importlib
    import pkgutil

    from fastapi.routing import APIRoute, APIWebSocketRoute

    import server.api
    from protocol.messages import API_PREFIX

    schema = json.loads(_schema_text())
    routes = {(m.upper(), _norm(path)) for path, item in schema["paths"].items() for m in item}
    for info in pkgutil.iter_modules(server.api.__path__):
        module = importlib.import_module(f"server.api.{info.name}")
        prefix = "" if info.name == "page" else API_PREFIX
        router = getattr(module, "router", None)
        for r in router.routes if router is not None else []:
            if isinstance(r, APIWebSocketRoute):
                routes.add(("WS", _norm(prefix + r.path)))
            elif isinstance(r, APIRoute) and not r.include_in_schema:
                routes |= {(m, _norm(prefix + r.path)) for m in r.methods - {"HEAD"}}
    return routes


def _norm(path: str) -> str:
    return re.sub(r"\{[^}]*\}", "{}", path.strip().strip("`"))


def _documented_rows() -> list[tuple[set[str], set[str], str]]:
    """(methods, paths, where) of every row of the route tables (``| method | path | what |``)."""
    rows = []
    for page in pages():
        in_table = False
        for n, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            cells = [x.strip() for x in line.strip().strip("|").split("|")]
            if cells[:2] == ["method", "path"]:
                in_table = True
                continue
            if not line.startswith("|"):
                in_table = False
            if in_table and not set(cells[0]) <= set("- "):
                rows.append(({m.strip() for m in cells[0].split("·")},
                             {_norm(p) for p in cells[1].split("·")},
                             f"{page.relative_to(REPO)}:{n}"))
    return rows


def test_route_tables_name_exactly_the_avatars_routes() -> None:
    app = _app_routes()
    rows = _documented_rows()
    assert rows, "no route table found"
    missing = sorted(r for r in app if not any(r[0] in m and r[1] in p for m, p, _ in rows))
    assert not missing, f"routes of the app that no table documents: {missing}"
    app_paths = {p for _, p in app}
    for methods, paths, where in rows:
        assert paths <= app_paths, f"{where}: no such route: {sorted(paths - app_paths)}"
        for m in methods:
            assert any((m, p) in app for p in paths), f"{where}: no {m} on {sorted(paths)}"


@pytest.fixture(scope="module", autouse=True)
def _no_leftovers() -> Iterator[None]:
    """The tests write nothing into the checkout."""
    before = set(DOCS.iterdir())
    yield
    assert set(DOCS.iterdir()) == before
