"""Helpers shared by the benchmarks: timing, and the settings files they start servers on."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeat: int = 3) -> float:
    """The shortest of ``repeat`` wall-clock timings of ``fn()``, s."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def without_base(settings_text: str) -> str:
    """A settings file's text without its ``[base]`` table: the robot benches run the arm alone
    on the emulated servo bus (the Pioneer's serial port of ``config/poppy-torso.toml`` does not
    exist here, and the Avatar refuses to start without it)."""
    start = settings_text.find("\n[base]")
    if start < 0:
        return settings_text
    end = settings_text.find("\n[", start + 1)
    return settings_text[:start] + (settings_text[end:] if end >= 0 else "\n")


def with_control_process(settings_text: str, process: bool) -> str:
    """A settings file's text with ``avatar.control_process`` as asked, whatever the file says
    (both shipped files set it to true)."""
    text = re.sub(r"(?m)^control_process = .*\n", "", settings_text)
    assert "\n[avatar]\n" in text
    return text.replace("\n[avatar]\n",
                        f"\n[avatar]\ncontrol_process = {str(process).lower()}\n", 1)
