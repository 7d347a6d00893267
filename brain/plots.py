"""Figures in the style of the paper's (workspace, hand-space). Matplotlib, Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
from collections.abc import Sequence  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from brain.lattice import OUTSIDE, Lattice  # noqa: E402
from protocol.kinematics import Limb, forward  # noqa: E402
from protocol.scenario import SceneState  # noqa: E402

if TYPE_CHECKING:
    from brain.gcm import MapResult
    from brain.lattice import Occupancy
    from brain.trajectory import Trajectory
    from protocol.scenario import Scenario


def draw_limb(ax: plt.Axes, limb: Limb, joints: ArrayLike, *, alpha: float = 1.0,
              arm_colour: str = "black", foil_colour: str = "tab:blue") -> None:
    """The limb in the workspace (as the paper's Figure 1C): arm in black, foil in blue."""
    p = forward(limb, joints).points()
    ax.plot(p[:3, 0], p[:3, 1], "-o", color=arm_colour, lw=3, ms=4, alpha=alpha)
    ax.plot(p[2:, 0], p[2:, 1], "-", color=foil_colour, lw=2, alpha=alpha)


def limb_figure(limb: Limb, configurations: ArrayLike, path: Path, title: str = "") -> Path:
    """A workspace figure with the reach circles and the given configurations ``(n, 3)``."""
    q = np.atleast_2d(np.asarray(configurations, dtype=float))
    fig, ax = plt.subplots(figsize=(5, 5))
    ring = np.linspace(0, 2 * np.pi, 256)
    for radius, style in ((limb.reach_max, "--"), (limb.reach_max + limb.foil, ":")):
        ax.plot(radius * np.cos(ring), radius * np.sin(ring), style, color="grey", lw=0.8)
    for i, qi in enumerate(q):
        draw_limb(ax, limb, qi, alpha=0.35 + 0.65 * (i + 1) / len(q))
    ax.set_aspect("equal")
    ax.set_xlabel("x1 (m)")
    ax.set_ylabel("x2 (m)")
    ax.set_title(title or "limb in the workspace")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


# ------------------------------------------------------------------------ strategies (Fig 5)

ATTRIBUTE_COLOURS = {"": "#cccccc", "I": "#1f77b4", "L": "#d62728", "V": "#2ca02c",
                     "IL": "#9467bd", "IV": "#17becf", "LV": "#ff7f0e", "ILV": "#000000"}


def _cells_xyz(lattice, cells: np.ndarray) -> np.ndarray:
    """``(n, 3)``: hand x1, hand x2 (m) and α (rad) of lattice cells ``(n, 3)``."""
    c = np.asarray(cells, dtype=int).reshape(-1, 3)
    hands = lattice.hand_grid[c[:, 0], c[:, 1]]
    return np.column_stack([hands, lattice.alphas[c[:, 2]]])


def _hand_space_axes(fig, pos: int | tuple[int, int, int], title: str):
    ax = fig.add_subplot(*pos, projection="3d") if isinstance(pos, tuple) else \
        fig.add_subplot(pos, projection="3d")
    ax.set_xlabel("xh1 (m)")
    ax.set_ylabel("xh2 (m)")
    ax.set_zlabel("α (rad)")
    ax.set_title(title, fontsize=9)
    return ax


def strategy_maps_figure(result, path: Path) -> Path:
    """Figure 5A-like: M1 with D1 (green) and A1 (pink), the chosen parry in red; and the
    chosen parry's second-order map M2 with its attack set A2."""
    lat = result.lattice
    fig = plt.figure(figsize=(11, 5))
    ax = _hand_space_axes(fig, (1, 2, 1), "M1: defence D1 (green), attack A1 (pink)")
    for mask, colour in ((result.m1.defence, "tab:green"), (result.m1.attack, "tab:pink")):
        xyz = _cells_xyz(lat, np.argwhere(mask))
        ax.scatter(*xyz.T, s=2, c=colour, alpha=0.35, depthshade=False)
    xyz0 = _cells_xyz(lat, np.array([result.m1.start]))
    ax.scatter(*xyz0.T, s=40, c="tab:blue", marker="o")
    if result.best >= 0:
        ax.scatter(*_cells_xyz(lat, result.d1[result.best]).T, s=60, c="red", marker="*")
    ax2 = _hand_space_axes(fig, (1, 2, 2), "M2 of the chosen parry: A2 (pink)")
    if result.m2_best is not None:
        xyz = _cells_xyz(lat, np.argwhere(result.m2_best.attack))
        ax2.scatter(*xyz.T, s=2, c="tab:pink", alpha=0.5, depthshade=False)
        ax2.scatter(*_cells_xyz(lat, result.d1[result.best]).T, s=60, c="red", marker="*")
        if result.riposte is not None:
            ax2.scatter(*_cells_xyz(lat, np.array([result.riposte[0]])).T, s=60, c="gold",
                        marker="*")
    return _save(fig, path)


def fitness_figure(result, path: Path) -> Path:
    """Figure 5C-like: imminence, lethality and versatility over D1."""
    xyz = _cells_xyz(result.lattice, result.d1)
    fig = plt.figure(figsize=(14, 4.6))
    for i, name in enumerate(("imminence", "lethality", "versatility"), start=1):
        ax = _hand_space_axes(fig, (1, 3, i), f"F_{name[:3]} over D1")
        sc = ax.scatter(*xyz.T, s=4, c=getattr(result.features, name), cmap="viridis",
                        vmin=0, vmax=1, depthshade=False)
        fig.colorbar(sc, ax=ax, shrink=0.6)
    return _save(fig, path)


def semantic_figure(result, path: Path) -> Path:
    """Figure 5D-like: each motif of D1 coloured by its attributes (I, L, V)."""
    xyz = _cells_xyz(result.lattice, result.d1)
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = _hand_space_axes(fig, 111, f"semantic map over D1 (threshold {result.threshold})")
    attrs = np.array(result.attributes)
    for combo, colour in ATTRIBUTE_COLOURS.items():
        sel = attrs == combo
        if sel.any():
            ax.scatter(*xyz[sel].T, s=5, c=colour, label=combo or "none", depthshade=False)
    ax.legend(loc="upper left", fontsize=8, markerscale=3)
    return _save(fig, path)


def _draw_scene(ax, scene) -> None:
    if scene.body is not None:
        x0, x1, y0, y1 = scene.body
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="tab:pink", alpha=0.5))
    if scene.blade is not None:
        b = scene.blade
        ax.plot(b[:, 0], b[:, 1], "-o" if len(b) == 1 else "-", color="tab:green", lw=3)
    for shape, pts in scene.obstacles:
        ax.plot(pts[:, 0], pts[:, 1], "s-" if shape != "point" else "s", color="grey")


def chain_animation(scenario, limb: Limb, trajectory, parry_time,
                    path: Path, fps: int = 25) -> Path:
    """Figure 5B-like, animated (GIF): the chain executed in the workspace with the scene on
    its script (each reaction starting at its parry; ``parry_time`` one instant, several, or
    None for a direct attack)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    from protocol.scenario import parry_instants, scene_at

    parries = parry_instants(parry_time)
    t_end = float(trajectory.t_s[-1]) + 0.3
    frames = np.arange(0.0, t_end, 1.0 / fps)
    fig, ax = plt.subplots(figsize=(5, 5.5))

    def frame(t: float) -> None:
        ax.clear()
        ax.set_xlim(-0.35, 1.0)
        ax.set_ylim(-0.75, 0.6)
        ax.set_aspect("equal")
        _draw_scene(ax, scene_at(scenario, float(t), parry_time))
        q = np.array([np.interp(t, trajectory.t_s, trajectory.joints_rad[:, j])
                      for j in range(3)])
        draw_limb(ax, limb, q)
        done = sum(1 for p in parries if p <= t)
        what = ("attack" if not parries else "riposte" if done == len(parries)
                else f"parry {done + 1}" if len(parries) > 1 else "parry")
        ax.set_title(f"t = {t:.2f} s ({what})")

    anim = FuncAnimation(fig, frame, frames=frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- scenes

LABEL_COLOURS = {1: "tab:green", 2: "tab:blue", 3: "tab:red", 4: "tab:grey"}
"""attack green, defence blue, hit red, block grey."""


def draw_scene(ax: plt.Axes, scene: SceneState) -> None:
    """The opponent's body (pink rectangle), blade (red) and obstacles (grey) at one instant."""
    if scene.body is not None:
        x0, x1, y0, y1 = scene.body
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="pink", alpha=0.7, lw=0))
    if scene.blade is not None:
        b = scene.blade
        ax.plot(b[:, 0], b[:, 1], "-o" if len(b) == 1 else "-", color="red", lw=2.5, ms=5)
    for shape, pts in scene.obstacles:
        if shape == "rect":
            (x0, y0), (x1, y1) = pts.min(0), pts.max(0)
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="grey", alpha=0.6, lw=0))
        else:
            ax.plot(pts[:, 0], pts[:, 1], "-o", color="grey", lw=2, ms=4)


def workspace_figure(limb: Limb, scenes: Sequence[SceneState], joints: ArrayLike, path: Path,
                     title: str = "") -> Path:
    """The workspace at several instants (as the paper's Figures 1C and 3A): one panel per
    scene, with the subject's limb at ``joints`` (φ, θ, α), one configuration for every panel
    or ``(len(scenes), 3)``, one per panel, and its reach."""
    n = len(scenes)
    q = np.asarray(joints, dtype=float)
    per_panel = q.reshape(-1, 3) if q.ndim == 2 else np.repeat(q.reshape(1, 3), n, axis=0)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.6 * rows), squeeze=False)
    ring = np.linspace(0, 2 * np.pi, 256)
    reach = limb.reach_max + limb.foil
    for ax, scene, qi in zip(axes.ravel(), scenes, per_panel, strict=False):
        ax.plot(reach * np.cos(ring), reach * np.sin(ring), ":", color="grey", lw=0.8)
        draw_scene(ax, scene)
        draw_limb(ax, limb, qi)
        ax.set_xlim(-0.35, 1.0)
        ax.set_ylim(-0.75, 0.75)
        ax.set_aspect("equal")
        ax.set_title(f"t = {scene.t:.3f} s", fontsize=10)
        ax.set_xlabel("x1 (m)")
        ax.set_ylabel("x2 (m)")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(title or "workspace")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _legend(ax: plt.Axes) -> None:
    from brain.lattice import LABEL_NAMES

    handles = [plt.Line2D([], [], ls="", marker="s", color=c, label=LABEL_NAMES[k])
               for k, c in LABEL_COLOURS.items()]
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.8)


def handspace_figure(lattice: Lattice, labels: NDArray[np.uint8], path: Path, *,
                     start: tuple[ArrayLike, float] | None = None, title: str = "",
                     slices: int = 4) -> Path:
    """The occupied cells in hand-space (as the paper's Figure 1D): a 3-D scatter of the cells
    (hand x1, x2 in m, wrist α in rad) coloured by contact class, and ``slices`` cuts at fixed
    α. ``labels`` has the lattice's shape; ``start`` marks the subject's (hand, α)."""
    fig = plt.figure(figsize=(13, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    hands = lattice.hand_grid
    lo, hi = lattice.limb.wrist_range
    for lab, colour in LABEL_COLOURS.items():
        a, b, k = np.nonzero(labels == lab)
        if len(a):
            ax.scatter(hands[a, b, 0], hands[a, b, 1], lattice.alphas[k], s=2, color=colour,
                       alpha=0.35, depthshade=False)
    if start is not None:
        h, al = start
        h = np.asarray(h, dtype=float)
        ax.scatter([h[0]], [h[1]], [al], s=60, color="navy", marker="o")
    ax.set_xlabel("xh1 (m)")
    ax.set_ylabel("xh2 (m)")
    ax.set_zlabel("α (rad)")
    ax.set_zlim(lo, hi)
    _legend(ax)
    ks = np.linspace(0, lattice.k - 1, slices).round().astype(int)
    cmap = matplotlib.colors.ListedColormap(["white", *LABEL_COLOURS.values(), "#eeeeee"])
    norm = matplotlib.colors.BoundaryNorm([-0.5, 0.5, 1.5, 2.5, 3.5, 4.5, 5.5], cmap.N)
    ext = lattice.r * lattice.cell_m
    for i, k in enumerate(ks):
        sub = fig.add_subplot(2, 4, 3 + i + (2 if i >= 2 else 0))
        img = labels[:, :, k].astype(int)
        img[img == OUTSIDE] = 5
        sub.imshow(img.T, origin="lower", cmap=cmap, norm=norm, interpolation="nearest",
                   extent=(-ext, ext, -ext, ext))
        sub.set_title(f"α = {lattice.alphas[k]:+.2f} rad", fontsize=9)
        sub.tick_params(labelsize=7)
    fig.suptitle(title or "hand-space")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def extension_figure(limb: Limb, x: ArrayLike, path: Path, n: int = 48, title: str = "") -> Path:
    """The analytic extension E1, E2, E3 of a point (eqs 5–12) in hand-space, and the point
    in the workspace."""
    from brain.handspace import extension

    ext = extension(limb, np.asarray(x, dtype=float), n=n)
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1)
    ring = np.linspace(0, 2 * np.pi, 256)
    for radius, style in ((limb.upper_arm, ":"), (limb.reach_max, "--"),
                          (limb.reach_max + limb.foil, ":")):
        ax.plot(radius * np.cos(ring), radius * np.sin(ring), style, color="grey", lw=0.8)
    p = np.asarray(x, dtype=float)
    ax.plot([p[0]], [p[1]], "o", color="red")
    ax.set_aspect("equal")
    ax.set_title("x in the workspace")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    for seg, colour in zip(ext.segments, ("tab:orange", "tab:purple", "tab:red"), strict=True):
        h, a = seg.points()
        if len(h):
            ax3.scatter(h[:, 0], h[:, 1], a, s=1, color=colour, alpha=0.4, label=seg.segment)
    ax3.set_xlabel("xh1 (m)")
    ax3.set_ylabel("xh2 (m)")
    ax3.set_zlabel("α (rad)")
    ax3.legend(fontsize=8)
    ax3.set_title("E(x) = E1 ∪ E2 ∪ E3")
    if title:
        fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------- GCM figures

_LABEL_COLOURS = {1: "#e7298a", 2: "#1b9e77", 3: "#d95f02", 4: "#7f7f7f"}  # A, D, hit, block


def _label_image(label: np.ndarray) -> np.ndarray:
    """RGBA image of effective-object labels (transparent where free or outside)."""
    from matplotlib.colors import to_rgba

    out = np.zeros(label.shape + (4,))
    for lab, colour in _LABEL_COLOURS.items():
        out[label == lab] = to_rgba(colour)
    return out


def wave_snapshots(result: MapResult, occupancy: Occupancy | None, path: Path,
                   title: str = "") -> Path:
    """Figure 3B-like: the wave in the hand-space at three times, and the final map.

    Top row: the hand plane at λ0's wrist angle; bottom row: the hand plane seen along α (the
    earliest arrival over all wrist angles). The front (cells the wave reaches within a few
    cells' time before the snapshot) in light blue, cells already crossed in pale blue, the
    objects' extension at that instant in grey, effective objects frozen so far in pink (A),
    green (D), orange (hit) or dark grey (block). The last column is the final map G.
    """
    from matplotlib.colors import to_rgba

    lat = result.lattice
    g = result.arrival
    lab = result.label
    k0 = result.start[2]
    gmax = float(np.nanmax(g)) if result.reached.any() else 1.0
    times = [gmax * f for f in (0.15, 0.35, 0.6)]
    extent = (-lat.limb.reach_max, lat.limb.reach_max, -lat.limb.reach_max, lat.limb.reach_max)
    band = 3 * max(result.info.get("h_hand_s", 0.01), result.info.get("h_alpha_s", 0.01))
    fig, axes = plt.subplots(2, 4, figsize=(15, 7.5), constrained_layout=True)
    views = [("slice", lambda a: a[:, :, k0]),
             ("along α", lambda a: np.nanmin(a, axis=2) if a.dtype.kind == "f" else a.max(axis=2))]
    for row, (view, take) in enumerate(views):
        for col, t in enumerate(times):
            ax = axes[row, col]
            img = np.zeros(lat.shape[:2] + (4,))
            feas = lat.feasible.any(axis=2) if view != "slice" else lat.feasible[:, :, k0]
            img[feas] = to_rgba("#f2f2f2")
            gg = take(np.where(np.isfinite(g), g, np.inf)) if view != "slice" else g[:, :, k0]
            with np.errstate(invalid="ignore"):
                crossed = np.isfinite(gg) & (gg <= t)
                front = crossed & (gg > t - band)
            img[crossed] = to_rgba("#c6dbef")
            img[front] = to_rgba("#6baed6")
            if occupancy is not None:
                occ = occupancy.labels_at(result.t0 + t, lat.shape)
                occ2 = occ[:, :, k0] if view == "slice" else occ.max(axis=2)
                img[(occ2 != 0) & ~crossed] = to_rgba("#bdbdbd")
            frozen = np.where(result.effective_objects & (np.nan_to_num(g, nan=np.inf) <= t),
                              lab, 0)
            fz = frozen[:, :, k0] if view == "slice" else frozen.max(axis=2)
            li = _label_image(fz)
            img[li[..., 3] > 0] = li[li[..., 3] > 0]
            ax.imshow(np.transpose(img, (1, 0, 2)), origin="lower", extent=extent)
            ax.set_title(f"τ = {t * 1000:.0f} ms ({view})", fontsize=9)
        ax = axes[row, 3]
        gg = g[:, :, k0] if view == "slice" else np.where(
            np.isfinite(g).any(axis=2), np.where(np.isfinite(g), g, np.inf).min(axis=2), np.nan)
        im = ax.imshow(gg.T, origin="lower", extent=extent, cmap="Blues_r")
        fz = lab * result.effective_objects
        fz2 = fz[:, :, k0] if view == "slice" else fz.max(axis=2)
        ax.imshow(np.transpose(_label_image(fz2), (1, 0, 2)), origin="lower", extent=extent)
        ax.set_title(f"final map G ({view})", fontsize=9)
        fig.colorbar(im, ax=ax, label="G (s)", shrink=0.8)
    for ax in axes.flat:
        a0, b0, _ = result.start
        hx, hy = lat.hand_grid[a0, b0]
        ax.plot(hx, hy, "o", color="navy", ms=5)
        ax.set_xlabel("xh1 (m)")
        ax.set_ylabel("xh2 (m)")
    fig.suptitle(title or f"GCM ({result.solver} solver): wave snapshots and final map")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def handspace_trajectories(result: MapResult, trajectories: list[Trajectory], path: Path,
                           title: str = "") -> Path:
    """Figure 3C-like: the sets A (pink) and D (green) in the hand-space (xh1, xh2, α) and the
    trajectories (yellow) from λ0 (blue)."""
    lat = result.lattice
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for mask, colour, name in ((result.attack, _LABEL_COLOURS[1], "A"),
                               (result.defence, _LABEL_COLOURS[2], "D")):
        idx = np.argwhere(mask)
        if len(idx):
            h = lat.hand_grid[idx[:, 0], idx[:, 1]]
            ax.scatter(h[:, 0], h[:, 1], lat.alphas[idx[:, 2]], s=6, alpha=0.45, c=colour,
                       label=f"{name} ({len(idx)} cells)")
    for tr in trajectories:
        ax.plot(tr.hand[:, 0], tr.hand[:, 1], tr.alpha, color="gold", lw=2.5)
        ax.scatter(*tr.hand[-1], tr.alpha[-1], color="gold", s=30, edgecolor="k")
    a0, b0, k0 = result.start
    ax.scatter(*lat.hand_grid[a0, b0], lat.alphas[k0], color="blue", s=60, label="λ0")
    ax.set_xlabel("xh1 (m)")
    ax.set_ylabel("xh2 (m)")
    ax.set_zlabel("α (rad)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or "trajectories in the hand-space")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def workspace_unfoldings(limb: Limb, scenario: Scenario, trajectories: list[Trajectory],
                         path: Path, names: list[str] | None = None) -> Path:
    """Figure 3D-like: each trajectory unfolded in the workspace, the limb drawn at successive
    instants (darker = later), with the opponent at the final instant."""
    from protocol.scenario import scene_at

    n = max(len(trajectories), 1)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 5.5), squeeze=False)
    for i, tr in enumerate(trajectories):
        ax = axes[0, i]
        idx = np.unique(np.linspace(0, len(tr.times) - 1, 9).round().astype(int))
        for j, s in enumerate(idx):
            shade = 0.15 + 0.85 * (j + 1) / len(idx)
            draw_limb(ax, limb, tr.joints[s], alpha=shade)
        t_end = tr.t0 + float(tr.times[-1])
        scene = scene_at(scenario, t_end)
        if scene.blade is None:  # a parry labelled by a sample may end just before the blade
            scene = min((scene_at(scenario, t_end + dt) for dt in (0.005, 0.01, -0.005)),
                        key=lambda s: s.blade is None)
        if scene.body is not None:
            x0, x1, y0, y1 = scene.body
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color="pink", alpha=0.6))
        if scene.blade is not None:
            bl = scene.blade
            ax.plot(bl[:, 0], bl[:, 1], "-o" if len(bl) == 1 else "-", color="green", lw=3)
        for shape, pts in scene.obstacles:
            ax.plot(pts[:, 0], pts[:, 1], "s-" if shape != "point" else "s", color="grey")
        ax.set_aspect("equal")
        ax.set_xlim(-0.35, 1.0)
        ax.set_ylim(-0.75, 0.6)
        ax.set_xlabel("x1 (m)")
        ax.set_ylabel("x2 (m)")
        label = names[i] if names else f"trajectory {i + 1}"
        ax.set_title(f"{label}: {tr.times[-1] * 1000:.0f} ms", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def network_states_figure(result: MapResult, occupancy: Occupancy | None, path: Path,
                          title: str = "") -> Path:
    """Figure 3B from the network itself: its state u(τ) at the instants of ``result.states``
    (a map of the ``"wave"`` solver made with ``snapshots_s``), and the final map G.

    Top row: the hand plane at λ0's wrist angle; bottom row: the largest u over all wrist
    angles. u in a blue scale (0 resting, 1 excited), the objects' extension at that instant
    in grey where u is still at rest, and the effective objects frozen so far in pink (A),
    green (D), orange (hit) or dark grey (block). The last column is the final map G.
    """
    if result.states is None or not result.states_s:
        raise ValueError("result: a map of the wave solver made with snapshots_s is needed")
    lat = result.lattice
    lab = result.label
    k0 = result.start[2]
    extent = (-lat.limb.reach_max, lat.limb.reach_max, -lat.limb.reach_max, lat.limb.reach_max)
    n = len(result.states_s)
    fig, axes = plt.subplots(2, n + 1, figsize=(3.8 * (n + 1), 7.5), constrained_layout=True)
    cmap = plt.get_cmap("Blues")
    for row, view in enumerate(("slice", "max over α")):
        for col, (t, u) in enumerate(zip(result.states_s, result.states, strict=True)):
            ax = axes[row, col]
            uu = u[:, :, k0] if view == "slice" else np.where(
                np.isfinite(u).any(axis=2), np.nanmax(np.nan_to_num(u, nan=-1.0), axis=2),
                np.nan)
            img = np.zeros(lat.shape[:2] + (4,))
            feas = np.isfinite(uu)
            img[feas] = cmap(np.clip(np.nan_to_num(uu[feas]), 0.0, 1.0) * 0.85 + 0.05)
            if occupancy is not None:
                occ = occupancy.labels_at(result.t0 + t, lat.shape)
                occ2 = occ[:, :, k0] if view == "slice" else occ.max(axis=2)
                img[(occ2 != 0) & feas & (np.nan_to_num(uu) < 0.05)] = (0.74, 0.74, 0.74, 1.0)
            with np.errstate(invalid="ignore"):
                frozen = np.where(result.effective_objects & (result.arrival <= t), lab, 0)
            fz = frozen[:, :, k0] if view == "slice" else frozen.max(axis=2)
            li = _label_image(fz)
            img[li[..., 3] > 0] = li[li[..., 3] > 0]
            ax.imshow(np.transpose(img, (1, 0, 2)), origin="lower", extent=extent)
            ax.set_title(f"u at t = {t * 1000:.0f} ms ({view})", fontsize=9)
        ax = axes[row, n]
        g = result.arrival
        gg = g[:, :, k0] if view == "slice" else np.where(
            np.isfinite(g).any(axis=2), np.where(np.isfinite(g), g, np.inf).min(axis=2), np.nan)
        im = ax.imshow(gg.T, origin="lower", extent=extent, cmap="Blues_r")
        fz = lab * result.effective_objects
        fz2 = fz[:, :, k0] if view == "slice" else fz.max(axis=2)
        ax.imshow(np.transpose(_label_image(fz2), (1, 0, 2)), origin="lower", extent=extent)
        ax.set_title(f"final map G ({view})", fontsize=9)
        fig.colorbar(im, ax=ax, label="G (s)", shrink=0.8)
    for ax in axes.flat:
        a0, b0, _ = result.start
        hx, hy = lat.hand_grid[a0, b0]
        ax.plot(hx, hy, "o", color="navy", ms=5)
        ax.set_xlabel("xh1 (m)")
        ax.set_ylabel("xh2 (m)")
    fig.suptitle(title or "GCM: the network's state u(τ) at three instants, and the final map")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------ bout figure

def bout_figure(frames: Sequence[Any], plans: Sequence[tuple[str, float, Any, Any]],
                events: Sequence[Any], limb: Limb, path: Path, title: str = "") -> Path:
    """One live bout (``brain fence``) as it was observed, planned and played: on the left
    the plane P — the opponent's blade as observed (coloured by time), its body at the
    detection, each chain's planned foil tip and its prediction of the blade at its planned
    parry, the foil tip as the Avatar played it, and the contacts; on the right the foil
    tip's x1 and x2 against the bout's clock, planned and played, with the detection, each
    re-plan, the parry and the hit.

    ``frames``: the telemetry (:class:`protocol.messages.Telemetry`); ``plans``: for each
    chain streamed, ``(label, deadline s, chain, prediction)`` (a
    :class:`brain.planning.result.ChainTrajectory` on its deadline's clock, a
    :class:`brain.predict.Prediction`); ``events``: the Avatar's contact events."""
    fig, (ax, tl) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1, 1.2]})
    clock = [f.scene_t_s if f.scene_t_s is not None
             else (f.opponent.t_s if f.opponent is not None else None) for f in frames]
    seen = [(t, f) for t, f in zip(clock, frames, strict=True) if t is not None]
    t_all = np.array([t for t, _ in seen]) if seen else np.zeros(0)
    cmap = plt.get_cmap("viridis")
    span = (float(t_all.min()), float(t_all.max())) if t_all.size else (0.0, 1.0)
    last = -1.0
    for t, f in seen:
        blade = f.opponent.blade_m if f.opponent is not None else None
        if blade is None or len(blade) < 2 or t - last < 0.1:
            continue
        last = t
        b = np.asarray(blade)
        c = cmap((t - span[0]) / max(span[1] - span[0], 1e-9))
        ax.plot(b[:, 0], b[:, 1], color=c, lw=1.2, alpha=0.7)
    # the body as observed when the blade first came (the detection is a frame or two later)
    with_blade = [t for t, f in seen if f.opponent is not None and f.opponent.blade_m]
    t_body = plans[0][1] - 0.3 if plans else (with_blade[0] if with_blade else span[0])
    body = next((f.opponent.body_m for t, f in seen if f.opponent is not None
                 and f.opponent.body_m is not None and t >= t_body), None)
    if body is not None:
        x0, x1, y0, y1 = body
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.4", ls="--",
                               label="body (observed)"))
    if events and seen:  # the arm as it was at the first contact
        i = int(np.argmin(np.abs(t_all - events[0].t_s)))
        q = [j.position_rad for j in seen[i][1].joints]
        draw_limb(ax, limb, q, alpha=0.35, arm_colour="0.3", foil_colour="0.3")
    tips = np.array([f.tip_m for _, f in seen]) if seen else np.zeros((0, 2))
    if tips.size:
        ax.plot(tips[:, 0], tips[:, 1], color="k", lw=1.6, label="foil tip, played")
        tl.plot(t_all, tips[:, 0], color="k", lw=1.4, label="x1 played")
        tl.plot(t_all, tips[:, 1], color="k", lw=1.4, ls="--", label="x2 played")
    for i, (label, deadline, chain, pred) in enumerate(plans):
        colour = f"C{i}"
        tip = forward(limb, chain.joints_rad).tip
        ax.plot(tip[:, 0], tip[:, 1], color=colour, lw=1.2, label=f"foil tip, {label}")
        times = deadline + chain.t_s
        tl.plot(times, tip[:, 0], color=colour, lw=1.0)
        tl.plot(times, tip[:, 1], color=colour, lw=1.0, ls="--")
        if pred is not None and pred.blade is not None and len(chain.parry_times_s):
            at = deadline + float(chain.parry_times_s[0])
            b = pred.blade.at(at)
            ax.plot(b[:, 0], b[:, 1], color=colour, ls=":", lw=2.0,
                    label=f"blade predicted at {at:.2f} s")
        tl.axvline(deadline, color=colour, ls=":", lw=0.8)
    marks = {"defence": ("o", "parry"), "attack": ("*", "hit"), "hit": ("x", "touched")}
    shown: set[str] = set()
    for e in events:
        marker, name = marks.get(e.kind, ("+", e.kind))
        lab = None if name in shown else f"{name} ({e.link}, {e.object})"
        shown.add(name)
        ax.plot(*e.point_m, marker=marker, ms=10, color="crimson", ls="none", label=lab)
        tl.axvline(e.t_s, color="crimson", lw=0.8)
        tl.text(e.t_s, 1.0, f" {name}", transform=tl.get_xaxis_transform(), color="crimson",
                va="top", fontsize=8, rotation=90)
    ax.set_aspect("equal")
    ax.set_xlabel("x1, m (towards the opponent)")
    ax.set_ylabel("x2, m")
    ax.set_title(title or "the bout in the plane P")
    ax.legend(fontsize=7, loc="lower left")
    tl.set_xlabel("the bout's clock, s (dotted: each chain's deadline)")
    tl.set_ylabel("foil tip, m (solid x1, dashed x2)")
    tl.set_title("planned (colours) and played (black)")
    return _save(fig, path)
