"""Inverse kinematics throughput: the vectorised eq 16 against a per-point Python loop."""

from __future__ import annotations

import math

import numpy as np

from bench._timing import best_of
from protocol.kinematics import Limb, inverse

LIMB = Limb(0.15, 0.15, 0.45)


def _loop_ik(hands: np.ndarray, alphas: np.ndarray) -> list[tuple[float, float, float]]:
    """The baseline: eq 16 with math, one point at a time."""
    out = []
    rho, ell = LIMB.upper_arm, LIMB.forearm
    for (x, y), a in zip(hands, alphas, strict=True):
        r = math.hypot(x, y)
        theta = math.pi - math.acos((r * r - rho * rho - ell * ell) / (2 * rho * ell))
        phi = math.atan2(y, x) - math.acos((rho * rho + r * r - ell * ell) / (2 * rho * r))
        out.append((phi, theta, float(a)))
    return out



def main() -> None:
    rng = np.random.default_rng(0)
    n = 100_000
    r = rng.uniform(0.02, 0.29, n)
    ang = rng.uniform(-math.pi, math.pi, n)
    hands = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)
    alphas = rng.uniform(-1.5, 1.5, n)
    t_vec = best_of(lambda: inverse(LIMB, hands, alphas), repeat=5)
    t_loop = best_of(lambda: _loop_ik(hands, alphas), repeat=2)
    print(f"inverse kinematics, {n} points: vectorised {n / t_vec / 1e6:.2f} M points/s, "
          f"python loop {n / t_loop / 1e6:.3f} M points/s, ratio {t_loop / t_vec:.1f}x")
