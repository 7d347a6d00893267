"""The control process's controller answers the routes as the threaded one: every public
method of :class:`server.controller.Controller` a route may call exists on
:class:`server.control.process.ProcessController` with the same parameters, and so do the
attributes the routes read and write. (A puppet scene, issue 16, was the threaded
controller's alone until config/virtual.toml shipped the process: its route failed with a
500 there.)"""

from __future__ import annotations

import ast
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

from protocol.settings import Settings
from server.backends import create_backend
from server.control.process import ProcessController
from server.controller import Controller

REPO = Path(__file__).resolve().parents[2]
# Controller's public members that are not the routes' interface: its parts, and the
# render request the child's own renderer answers (ProcessController.render does it here)
NOT_THE_ROUTES = {"base", "render_request", "loop", "motion", "events", "scene"}


def _route_uses() -> set[str]:
    """The ``controller.<name>`` the routes and the fast path use."""
    used = set()
    for path in [*(REPO / "server" / "api").glob("*.py"), REPO / "server" / "fastpath.py"]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id == "controller"):
                used.add(node.attr)
    return used


def _parameters(fn: Callable[..., Any]) -> list[tuple[str, object, object]]:
    """Each parameter's name, kind and default."""
    return [(p.name, p.kind, p.default) for p in inspect.signature(fn).parameters.values()]


def test_every_public_method_has_the_same_parameters() -> None:
    for name, member in inspect.getmembers(Controller, callable):
        if name.startswith("_") or name in NOT_THE_ROUTES:
            continue
        twin = getattr(ProcessController, name, None)
        assert twin is not None, f"ProcessController has no {name}"
        assert _parameters(member) == _parameters(twin), name


def test_what_the_routes_use_is_there(virtual_settings: Settings) -> None:
    """On both controllers: a name the routes use that only one of them has fails there."""
    used = _route_uses()
    assert {"move_joint", "pose_puppet", "bout", "load_scene"} <= used  # the walk finds them
    process = ProcessController(virtual_settings, create_backend)  # neither is started
    thread = Controller(virtual_settings, create_backend)
    try:
        for controller in (process, thread):
            # on the class (a method, a property: not read, nothing has run) or set by
            # __init__
            missing = sorted(n for n in used
                             if not hasattr(type(controller), n) and n not in vars(controller))
            assert not missing, f"the routes use {missing}, which {type(controller).__name__} lacks"
    finally:
        process.renderer.close()
        thread.renderer.close()
