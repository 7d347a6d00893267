"""The lazy refinement of the frozen cells (issue 14 B; docs/occupancy.md, "The refinement's
caches"): refined maps at r = K = 32 on renewed-attack, the uncached first version
(``refined_march(cache=False)``: one shell a round, everything refined afresh) against the
cached one, in the same run: M1 on a fresh scene, M1 again on the same scene, and the reaction
map from M1's earliest defence cell (a new scene), each with the swept window. Both end on the
same map where the uncached one is not capped (16 rounds). Prints the load average too."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from brain import gcm
from brain.handspace.occupancy import cell_geometry, lazy_scene
from brain.lattice import Lattice
from brain.planning.context import PlanningContext
from protocol.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "scenarios" / "renewed-attack.yaml"


def _march(lat: Lattice, scene, start, t0: float, span: float, cache: bool) -> tuple:
    hh, ha = gcm.spacing(lat, SPEEDS[0])
    t = time.perf_counter()
    g, lab, _, rounds, refined = gcm.refined_march(lat, scene, hh, ha, start, t0=t0,
                                                   t_max=span, window=None, cache=cache)
    return time.perf_counter() - t, rounds, refined, g, lab


SPEEDS: list = []


def main() -> None:
    s = load_scenario(SCENARIO)
    SPEEDS.append(s.speeds)
    lat = Lattice(s.limb_model(), 32, 32)
    cell_geometry(lat)
    ctx = PlanningContext.compile(s, lat, window=None, refine_depth=0)
    m = ctx.first_map()  # warm kernels; the unrefined M1
    c = tuple(int(v) for v in np.argwhere(m.defence)[np.argmin(m.arrival[m.defence])])
    tp = ctx.t0 + float(m.arrival[c])
    print(f"load average {os.getloadavg()[0]:.1f}; renewed-attack r = K = 32, window None, "
          f"depth 1; reaction map from {c} at {tp:.3f} s")
    for cache in (False, True):
        first = lazy_scene(s, lat)
        a = _march(lat, first, ctx.start, ctx.t0, ctx.span_s, cache)
        b = _march(lat, first, ctx.start, ctx.t0, ctx.span_s, cache)
        react = ctx.reaction((tp,))
        react.refined.clear()  # a scene no map has refined yet
        r = _march(lat, react, c, tp, ctx.span_s, cache)
        name = "cached  " if cache else "uncached"
        for what, x in (("M1", a), ("M1 again", b), ("reaction map", r)):
            print(f"  {name} {what:>13s}: {x[0]:6.2f} s, {x[1]:2d} rounds, {x[2]:5d} cells "
                  f"refined, {int(np.isfinite(x[3]).sum())} reached")


if __name__ == "__main__":
    main()
