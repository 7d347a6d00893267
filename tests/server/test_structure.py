"""The server's structure: no circle of imports (lazy imports inside functions counted), and
every domain exception of the controller answered by the one table of ``server/errors.py``."""

from __future__ import annotations

import ast
from pathlib import Path

from server.control import errors as domain
from server.errors import DOMAIN_ANSWERS, answer_for

SERVER = Path(__file__).resolve().parents[2] / "server"


def _module(path: Path) -> str:
    parts = path.relative_to(SERVER.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the server modules it imports (anywhere in its file)."""
    modules = {_module(p): p for p in SERVER.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)) is not None:
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)) is not None:
            return found
    return None


def test_the_finder_finds_a_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_circle_of_imports_in_the_server() -> None:
    graph = import_graph()
    assert "server.base.drive" in graph and "server.control.loop" in graph
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or [])


def test_every_domain_exception_has_its_answer() -> None:
    kinds = [k for k in vars(domain).values()
             if isinstance(k, type) and issubclass(k, domain.ControlError)
             and k is not domain.ControlError]
    assert len(kinds) >= 10
    assert set(kinds) == set(DOMAIN_ANSWERS)


def test_answers_carry_the_hint_that_clears_them() -> None:
    found = answer_for(domain.TrajectoryRunning("t7"))
    assert found is not None
    status, item = found
    assert status == 409 and item.field == "trajectory"
    assert item.reason == "trajectory t7 is running: wait for it or DELETE /v1/arm/trajectories/t7"
    found = answer_for(domain.TorqueOff("wrist"))
    assert found is not None
    assert found[1].reason == 'torque is off: PUT /v1/joints/wrist/torque {"enabled": true} first'
    assert answer_for(ValueError("a bug")) is None
