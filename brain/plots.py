"""Figures in the style of the paper's (workspace, hand-space). Matplotlib, Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from protocol.kinematics import Limb, forward  # noqa: E402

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
