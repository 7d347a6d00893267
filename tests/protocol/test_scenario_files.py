"""Scenario files that would eat the machine (issue 18, item 5): a 1 KB YAML alias bomb used
more than 2.1 GB and ran for more than a minute; now aliases are refused (one message naming
the file and the line), and so are files over ``MAX_SCENARIO_BYTES``.

The bomb is loaded in a child process whose address space is capped at 1 GiB: a loader that
expands it dies of a MemoryError there (or hits the guard timeout) instead of taking the
machine with it, and the test fails."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from protocol.errors import SettingsError
from protocol.scenario import MAX_SCENARIO_BYTES, load_scenario
from tests.conftest import CONFIG

REPO = Path(__file__).resolve().parents[2]


def alias_bomb() -> str:
    """Nine levels of nine aliases each: 9⁹ ≈ 3.9·10⁸ strings from about 1 KB of text, under
    a key whose validation error quotes its value (and so expands it)."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 10):
        refs = ", ".join([f"*a{i - 1}"] * 9)
        lines.append(f"a{i}: &a{i} [{refs}]")
    return "\n".join(lines) + "\nname: bomb\nhorizon_s: *a9\n"


CHILD = textwrap.dedent("""
    import resource, sys
    resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
    from protocol.errors import SettingsError
    from protocol.scenario import load_scenario
    try:
        load_scenario(sys.argv[1])
    except SettingsError as err:
        print(err)
        sys.exit(2)
    sys.exit(0)
""")


def test_a_yaml_alias_bomb_is_refused_at_once_with_one_message(tmp_path: Path) -> None:
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(alias_bomb())
    assert bomb.stat().st_size < 1100
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1"}
    child = subprocess.run([sys.executable, "-c", CHILD, str(bomb)], capture_output=True,
                           text=True, env=env, cwd=REPO, timeout=120)
    assert child.returncode == 2, child.stderr[-2000:]
    message = child.stdout.strip()
    assert message.startswith(f"{bomb}: not valid YAML"), message
    assert "aliases (*a0) are not allowed" in message and "line 2" in message, message
    assert "Traceback" not in child.stderr


def test_one_alias_is_refused_too(tmp_path: Path) -> None:
    p = tmp_path / "alias.yaml"
    src = (CONFIG / "scenarios" / "parry-riposte.yaml").read_text()
    p.write_text(src + "\nx_anchor: &here 1\ny_alias: *here\n")
    with pytest.raises(SettingsError, match=r"aliases \(\*here\) are not allowed"):
        load_scenario(p)


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    with p.open("w") as f:
        f.write("name: big\n")
        f.write("#" * (MAX_SCENARIO_BYTES + 1) + "\n")
    with pytest.raises(SettingsError, match=f"over the limit of {MAX_SCENARIO_BYTES} bytes"):
        load_scenario(p)
    j = tmp_path / "big.json"
    j.write_text(" " * (MAX_SCENARIO_BYTES + 1) + "{}")
    with pytest.raises(SettingsError, match="over the limit"):
        load_scenario(j)


def test_the_examples_still_load() -> None:
    for path in sorted((CONFIG / "scenarios").glob("*.yaml")):
        assert path.stat().st_size < MAX_SCENARIO_BYTES
        load_scenario(path)
