"""Figures of a scenario (``brain scene``): the workspace at a few instants, the occupancy of
the hand-space then and over the whole horizon, and the analytic extension (eqs 5–12) of one
point of the scene."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from brain import plots
from brain.gcm import scenario_start
from brain.handspace import labels_at, occupancy
from brain.lattice import ATTACK, DEFENCE, HIT, LABEL_NAMES
from brain.planning.context import make_lattice
from protocol.errors import SettingsError
from protocol.kinematics import inverse
from protocol.scenario import Scenario, scene_at


def start_joints(scenario: Scenario) -> np.ndarray:
    """``(3,)`` the subject's start configuration, rad (the scenario's joints, or the inverse
    kinematics of its hand and wrist)."""
    if scenario.start.joints_rad is not None:
        return np.array(scenario.start.joints_rad, dtype=float)
    hand, alpha = scenario_start(scenario, scenario.limb_model())
    return inverse(scenario.limb_model(), hand, alpha, field="start.hand_m")


def draw_scene_figures(scenario: Scenario, out: Path, *, r: int | None = None,
                       k: int | None = None, times: Sequence[float] | None = None,
                       parry_time: float | None = None) -> dict[str, Any]:
    """Write the figures to ``out``; returns what was drawn (files, lattice, timings).

    Raises:
        SettingsError: a lattice size out of bounds, or a time outside the horizon.
    """
    limb = scenario.limb_model()
    lattice = make_lattice(scenario, r, k)
    ts = ([float(t) for t in times] if times else
          [float(t) for t in np.linspace(0.0, scenario.horizon_s, 5)])
    for i, t in enumerate(ts):
        if not 0.0 <= t <= scenario.horizon_s:
            raise SettingsError(f"--times[{i}]: {t} s lies outside [0, {scenario.horizon_s}] s, "
                                "the scenario's horizon")
    tp = parry_time
    hand0, alpha0 = scenario_start(scenario, limb)
    q0 = start_joints(scenario)
    out.mkdir(parents=True, exist_ok=True)
    written = [plots.workspace_figure(limb, [scene_at(scenario, t, tp) for t in ts], q0,
                                      out / "workspace.png",
                                      title=f"{scenario.name}: workspace")]
    t0 = time.perf_counter()
    for t in ts:
        labels = labels_at(scenario, lattice, t, tp)
        counts = ", ".join(f"{LABEL_NAMES[lab]} {int((labels == lab).sum())}"
                           for lab in (ATTACK, DEFENCE, HIT))
        written.append(plots.handspace_figure(
            lattice, labels, out / f"handspace_t{t:.3f}.png", start=(hand0, alpha0),
            title=f"{scenario.name}: hand-space at t = {t:.3f} s (r = {lattice.r}, "
                  f"K = {lattice.k}; {counts})"))
    t1 = time.perf_counter()
    occ = occupancy(scenario, lattice, parry_time=tp, t_from=tp or 0.0)
    t2 = time.perf_counter()
    ever = np.zeros(lattice.size, dtype=np.uint8)
    cell = np.repeat(np.arange(lattice.size), np.diff(occ.offsets))
    for lab in (4, ATTACK, DEFENCE, HIT):  # later labels win, as the priority
        ever[cell[occ.label == lab]] = lab
    ever = ever.reshape(lattice.shape)
    ever[~lattice.feasible] = 255
    written.append(plots.handspace_figure(
        lattice, ever, out / "handspace_union.png", start=(hand0, alpha0),
        title=f"{scenario.name}: cells ever occupied up to {occ.horizon:.2f} s "
              "(highest-priority label)"))
    # the analytic extension (eqs 5–12) of one point of the scene: the blade's tip when the
    # blade is in the plane at a drawn time, else the body's upper front corner
    point, what = None, ""
    for t in ts:
        blade = scene_at(scenario, t, tp).blade
        if blade is not None:
            point, what = blade[-1], f"the blade's tip at t = {t:.3f} s"
            break
    body = scene_at(scenario, ts[0], tp).body
    if point is None and body is not None:
        point, what = np.array([body[0], body[3]]), "the body's upper front corner"
    if point is not None:
        written.append(plots.extension_figure(limb, point, out / "extension.png",
                                              title=f"E(x) of {what}"))
    return {"files": [str(p) for p in written], "r": lattice.r, "k": lattice.k,
            "feasible": int(lattice.feasible.sum()),
            "labels_ms_per_time": 1e3 * (t1 - t0) / len(ts), "occupancy_s": t2 - t1,
            "intervals": int(len(occ.label))}
