"""The fast solver's second-order upwind update (issue 14, item C): analytic detours, the exact
metric on an empty box, FMM-2 in plain Python, and scikit-fmm on the project's own lattice."""

from __future__ import annotations

import numpy as np
import pytest

from brain import gcm
from brain.gcm import fast
from brain.lattice import Lattice
from protocol.kinematics import Limb, forward
from protocol.scenario import Speeds
from tests.brain import naive_gcm as naive

H_HAND = 0.3 / 32  # s per hand step: 9.4 mm cells at 1 m/s
H_ALPHA = np.pi / 32 / 6.0  # s per wrist step: 0.098 rad at 6 rad/s


def exact(shape: tuple[int, ...], start: tuple[int, ...], hh: float, ha: float) -> np.ndarray:
    """The subject's metric distance from ``start`` (the straight move), s."""
    a, b, k = np.indices(shape)
    return np.sqrt(((a - start[0]) ** 2 + (b - start[1]) ** 2) * hh**2
                   + ((k - start[2]) * ha) ** 2)


def around_a_cylinder(shape: tuple[int, int, int], start: tuple[int, int, int],
                      centre: tuple[float, float], radius: float, hh: float, ha: float
                      ) -> np.ndarray:
    """The exact geodesic distance, s, from ``start`` in a box without the cylinder of hand
    radius ``radius`` cells about ``centre`` (a disc of the hand plane, every α).

    The free space is (plane − disc) × α-line, a product of metric spaces: the shortest move
    is the plane's shortest path (the straight segment where it misses the disc, else tangent,
    arc, tangent: sqrt(d1² − R²) + sqrt(d2² − R²) + R·(θ − acos(R/d1) − acos(R/d2))) combined
    with the straight wrist move, L = sqrt(L_hand² + Δα²)."""
    a, b, k = np.indices(shape).astype(float)
    px, py = (a - centre[0]) * hh, (b - centre[1]) * hh
    sx, sy = (start[0] - centre[0]) * hh, (start[1] - centre[1]) * hh
    r = radius * hh
    dx, dy = px - sx, py - sy
    seg2 = dx * dx + dy * dy
    u = np.clip(-(sx * dx + sy * dy) / np.where(seg2 > 0, seg2, 1.0), 0.0, 1.0)
    clear = np.hypot(sx + u * dx, sy + u * dy) >= r
    d1 = np.hypot(sx, sy)
    d2 = np.maximum(np.hypot(px, py), r)
    theta = np.arccos(np.clip((sx * px + sy * py) / (d1 * d2), -1.0, 1.0))
    arc = (np.sqrt(d1**2 - r**2) + np.sqrt(d2**2 - r**2)
           + r * (theta - np.arccos(r / d1) - np.arccos(r / d2)))
    hand = np.where(clear, np.sqrt(seg2), arc)
    return np.sqrt(hand**2 + ((k - start[2]) * ha) ** 2)


def around_a_polygon(s: np.ndarray, t: np.ndarray, verts: np.ndarray) -> float:
    """The shortest path length from s to t (2-D) outside a convex polygon (vertices
    counter-clockwise), by brute force: the straight segment if it is clear, else the shortest
    of all paths s → visible vertex i → along the boundary either way → vertex j visible from
    t → t. Every such path stays outside the polygon and the taut string is one of them."""
    e = np.roll(verts, -1, axis=0) - verts
    normal = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward, for counter-clockwise order

    def visible(p: np.ndarray) -> np.ndarray:
        out = ((p - verts) * normal).sum(axis=1) >= -1e-12  # p outside edge i's line
        return out | np.roll(out, 1)  # vertex i lies on edges i − 1 and i

    # straight segment clear when it lies outside some edge's line entirely
    side_s = ((s - verts) * normal).sum(axis=1)
    side_t = ((t - verts) * normal).sum(axis=1)
    if ((side_s >= 0) & (side_t >= 0)).any():
        return float(np.linalg.norm(t - s))
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(e, axis=1))])
    perimeter = cum[-1]
    i = np.flatnonzero(visible(s))
    j = np.flatnonzero(visible(t))
    ccw = (cum[j][None, :] - cum[i][:, None]) % perimeter
    arc = np.minimum(ccw, perimeter - ccw)
    total = (np.linalg.norm(verts[i] - s, axis=1)[:, None] + arc
             + np.linalg.norm(verts[j] - t, axis=1)[None, :])
    return float(total.min())


def test_the_cylinder_reference_is_the_shortest_path_around_the_disc() -> None:
    # sandwiched by brute force: the shortest path around the inscribed polygon (inside the
    # disc) is no longer, around the circumscribed one (containing it) no shorter
    shape, start, centre, radius = (81, 81, 3), (12, 40, 1), (40.0, 40.0), 12.0
    ref = around_a_cylinder(shape, start, centre, radius, 1.0, 1.0)
    n = 720
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    inner = np.array(centre) + radius * ring
    outer = np.array(centre) + radius / np.cos(np.pi / n) * ring
    s = np.array(start[:2], float)
    checked = 0
    for target in ((70, 44), (60, 40), (52, 28), (41, 70), (20, 45)):
        t = np.array(target, float)
        want = ref[target[0], target[1], start[2]]
        lo, hi = around_a_polygon(s, t, inner), around_a_polygon(s, t, outer)
        assert lo <= want * (1 + 1e-12) and want <= hi * (1 + 1e-12), target
        assert hi - lo < 1e-3 * want
        checked += int(want > np.linalg.norm(t - s) * (1 + 1e-6))  # a real detour
    assert checked >= 3
    # the wrist move combines as in a product space: one α step more, one h_alpha² more
    both = around_a_cylinder(shape, start, centre, radius, 1.0, 0.5)
    assert both[70, 44, 2] == pytest.approx(np.hypot(ref[70, 44, 1], 0.5))


@pytest.mark.parametrize("order", [1, 2])
def test_fast_solver_matches_a_naive_fmm_of_the_same_order(order: int) -> None:
    rng = np.random.default_rng(4)
    medium = rng.random((13, 13, 9)) > 0.25
    start = (6, 6, 4)
    medium[start] = True
    ref = naive.fmm(medium, 0.01, 0.016, start, order=order)
    g, _, _ = fast.march(medium, 0.01, 0.016, start, ball=1e-12, order=order)
    np.testing.assert_array_equal(np.isfinite(g), np.isfinite(ref))
    m = np.isfinite(ref)
    np.testing.assert_allclose(g[m], ref[m], rtol=1e-3, atol=1e-12)
    if order == 2:  # and second order is not first order in disguise
        first = naive.fmm(medium, 0.01, 0.016, start, order=1)
        assert np.median(np.abs(first[m] - ref[m]) / np.maximum(ref[m], 1e-9)) > 0.005


def test_second_order_on_an_empty_box_is_the_exact_metric_within_0_3_percent() -> None:
    # first order with the exact source ball: median 1.9 %, max 2.7 %; second order: median
    # 0.00 %, p95 0.12 %, max 0.27 % (it undershoots by up to 0.3 % before the straight-line
    # bound is applied)
    shape, s = (65, 65, 32), (32, 32, 16)
    d = exact(shape, s, H_HAND, H_ALPHA)
    far = d > 5 * max(H_HAND, H_ALPHA)
    g, _, accepted = fast.march(np.ones(shape, bool), H_HAND, H_ALPHA, s, order=2)
    assert accepted == g.size
    rel = g[far] / d[far] - 1
    assert rel.min() > -1e-9  # never faster than the straight move
    assert np.median(rel) < 0.001 and np.percentile(rel, 95) < 0.002 and rel.max() < 0.004
    # without the exact source ball second order still halves first order's error
    rel2 = fast.march(np.ones(shape, bool), H_HAND, H_ALPHA, s, ball=1e-12,
                      order=2)[0][far] / d[far] - 1
    rel1 = fast.march(np.ones(shape, bool), H_HAND, H_ALPHA, s, ball=1e-12,
                      order=1)[0][far] / d[far] - 1
    assert np.median(rel2) < 0.5 * np.median(rel1)


@pytest.mark.parametrize("order", [1, 2])
def test_a_detour_around_a_cylinder_is_the_tangent_and_arc(order: int) -> None:
    # a disc of radius 12 hand cells, every α, between λ0 and the cells behind it (the
    # shadow: the straight move is blocked, the geodesic hugs the disc). Measured against the
    # exact geodesic: first order median +3.3 %, p95 +6.0 %; second order +1.7 %, p95 +2.9 %;
    # scikit-fmm order 2 +1.9 %, p95 +3.3 %. What is left is the staircase of blocked cells
    # (a cell is blocked when its centre is in the disc): against a disc half a cell larger,
    # second order is +1.1 % (p95 1.9 %).
    shape, centre, radius = (81, 81, 24), (40.0, 40.0), 12.0
    a, b, _ = np.indices(shape)
    disc = (a - centre[0]) ** 2 + (b - centre[1]) ** 2 <= radius**2
    start = (12, 40, 12)
    g, _, _ = fast.march(~disc, H_HAND, H_ALPHA, start, order=order)
    ref = around_a_cylinder(shape, start, centre, radius, H_HAND, H_ALPHA)
    shadow = ~disc & (a > centre[0] + radius + 2) & (np.abs(b - centre[1]) < radius)
    assert shadow.sum() > 10000 and np.isfinite(g[shadow]).all()
    rel = g[shadow] / ref[shadow] - 1
    # both ways: never shorter than the geodesic (beyond rounding), and close to it
    assert rel.min() > -0.002
    assert np.median(rel) < (0.035 if order == 1 else 0.02)
    assert np.percentile(rel, 95) < (0.065 if order == 1 else 0.032)
    if order == 2:  # the gain of second order where the front bends around the obstacle
        first, _, _ = fast.march(~disc, H_HAND, H_ALPHA, start, order=1)
        assert np.median(first[shadow] / ref[shadow] - 1) > np.median(rel) + 0.01


def _project_lattice(paper_limb: Limb, r: int) -> tuple[np.ndarray, tuple[int, int, int],
                                                         float, float, np.ndarray]:
    """The r = K lattice of the paper's limb, λ0 at en garde, and a cylinder of hand cells
    (every α) placed in the reach between λ0 and the far side of the crescent."""
    lat = Lattice(paper_limb, r=r, k=r)
    speeds = Speeds(hand_m_s=1.0, wrist_rad_s=6.0)
    q = [-0.9, 2.0, 0.59]
    start = gcm.start_cell_of(lat, forward(paper_limb, q).hand, q[2])
    hh, ha = gcm.spacing(lat, speeds)
    a, b, _ = np.indices(lat.shape)
    scale = r / 24
    obstacle = ((a - 38 * scale) ** 2 + (b - 30 * scale) ** 2) <= (4 * scale) ** 2
    medium = lat.feasible & ~obstacle
    return medium, start, hh, ha, obstacle


def _scikit_fmm(medium: np.ndarray, start: tuple[int, int, int], hh: float, ha: float
                ) -> np.ndarray:
    """scikit-fmm's second-order travel time from λ0, s (+inf outside): its source is the
    zero level set of a sphere of 2.5 cells about λ0, added back to its times."""
    skfmm = pytest.importorskip("skfmm")
    r0 = 2.5 * max(hh, ha)
    phi = np.ma.MaskedArray(exact(medium.shape, start, hh, ha) - r0, ~medium)
    t = skfmm.travel_time(phi, np.ones(medium.shape), dx=[hh, hh, ha], order=2)
    return np.ma.filled(t, np.inf) + r0


@pytest.mark.parametrize("order", [1, 2])
def test_fast_solver_against_scikit_fmm_on_the_project_lattice_with_an_obstacle(
        paper_limb: Limb, order: int) -> None:
    # the real medium (reach, joint limits) with a cylinder in the way; the cells that need a
    # detour are those whose straight move from λ0 is blocked. Per-cell relative difference
    # (fast − scikit-fmm)/scikit-fmm, measured (r = K = 24): first order median +1.9 % on
    # every cell (p95 +3.1 %), +2.3 % on the detours (p5 +0.9 %); second order −0.6 % (p5
    # −1.4 %, p95 −0.1 %), −0.5 % on the detours (p5 −0.9 %). (scikit-fmm is itself ~0.3 %
    # longer than the exact detour around a cylinder, see above.)
    medium, start, hh, ha, obstacle = _project_lattice(paper_limb, 24)
    sk = _scikit_fmm(medium, start, hh, ha)
    g, _, _ = fast.march(medium, hh, ha, start, order=order)
    # the same cells are reached, both ways
    np.testing.assert_array_equal(np.isfinite(g), np.isfinite(sk))
    d = exact(medium.shape, start, hh, ha)
    sel = np.isfinite(g) & (d > 5 * max(hh, ha))
    empty = (np.zeros(medium.size + 1, np.int64), np.zeros(0), np.zeros(0),
             np.zeros(0, np.uint8))
    detour = np.zeros(medium.shape, bool)
    for c in np.argwhere(sel):
        if not fast.line_of_sight(medium, *start, *c, 0.0, 0.0, *empty):
            detour[tuple(c)] = True
    assert detour.sum() > 500 and (detour & ~medium).sum() == 0 and obstacle.any()
    for cells in (sel, detour):
        rel = g[cells] / sk[cells] - 1
        if order == 2:
            assert abs(np.median(rel)) < 0.01
            assert np.percentile(rel, 5) > -0.02 and np.percentile(rel, 95) < 0.01
        else:  # first order is longer than scikit-fmm by more than second order's error
            assert np.median(rel) > 0.01
    # and never faster than the straight move
    assert (g[sel] >= d[sel] * (1 - 1e-9)).all()


def test_order_is_validated() -> None:
    with pytest.raises(ValueError, match="order"):
        fast.march(np.ones((4, 4, 4), bool), H_HAND, H_ALPHA, (1, 1, 1), order=3)


def test_the_offline_planners_first_map_detours_around_the_body_as_scikit_fmm() -> None:
    """Issue 14 C on the planner's own map: static-target at r = K = 24 with the default
    (offline) maps, the body frozen as effective objects in the way. scikit-fmm (second
    order) on the lattice without the map's effective objects reaches the same cells, and the
    map's arrivals behind the body (the straight move blocked) are within 1 % of it: measured
    median −0.61 % (p5 −1.27 %, p95 −0.29 %); the same maps on the first order +2.76 %
    (p95 +3.84 %)."""
    from dataclasses import asdict

    from brain.lattice import FREE
    from brain.planning import OFFLINE_MAPS, PlanningContext
    from protocol.scenario import load_scenario
    from tests.conftest import CONFIG

    scenario = load_scenario(CONFIG / "scenarios" / "static-target.yaml")
    lat = Lattice(scenario.limb_model(), 24, 24)
    hh, ha = gcm.spacing(lat, scenario.speeds)
    medians = {}
    for order in (2, 1):
        ctx = PlanningContext.compile(scenario, lat, **(asdict(OFFLINE_MAPS) | {"order": order}))
        m = ctx.first_map()
        assert ctx.order == order and (order == 2) == (ctx.options == OFFLINE_MAPS)
        objects = m.reached & (m.label != FREE)
        medium = lat.feasible & ~objects
        sk = _scikit_fmm(medium, ctx.start, hh, ha)
        free = m.reached & (m.label == FREE)
        np.testing.assert_array_equal(free, np.isfinite(sk))  # the same cells, both ways
        far = free & (exact(medium.shape, ctx.start, hh, ha) > 5 * max(hh, ha))
        empty = (np.zeros(medium.size + 1, np.int64), np.zeros(0), np.zeros(0),
                 np.zeros(0, np.uint8))
        detour = np.zeros(medium.shape, bool)
        for c in np.argwhere(far):
            if not fast.line_of_sight(medium, *ctx.start, *c, 0.0, 0.0, *empty):
                detour[tuple(c)] = True
        assert objects.sum() > 100 and detour.sum() > 5000
        rel = m.arrival[detour] / sk[detour] - 1
        medians[order] = float(np.median(rel))
        if order == 2:
            assert np.percentile(rel, 5) > -0.02 and np.percentile(rel, 95) < 0.01
    assert abs(medians[2]) < 0.01 and medians[1] > 0.02, medians
