"""Figures in the style of the paper's (workspace, hand-space). Matplotlib, Agg backend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from protocol.kinematics import Limb, forward  # noqa: E402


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
