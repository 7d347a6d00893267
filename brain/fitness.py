"""Strategy fitness (eqs 22–25) and semantic attributes (section 3.3.2).

All features are defined over the cells λ1 of the defence set D1 of the first map: for each λ1,
its second-order map M2(λ1) has an attack set A2(λ1) with riposte times G_λ1(λ2) (s) and
lethalities L(λ2) ∈ [0, 1]. This module works on those numbers only, so that it can be tested
on maps small enough to work out by hand.

* Imminence, eq 22: F_imm(λ1) = 1 − T(λ1) / max_λ1' T(λ1'), with T(λ1) = min_{λ2∈A2(λ1)}
  G_λ1(λ2), the riposte time as printed; ``whole_chain=True`` uses G_λ0(λ1) + T(λ1) instead,
  the time of the whole parry–riposte.
* Lethality, eq 23: the mean of L over A2(λ1).
* Versatility, eq 24: |A2(λ1)| / max_λ1' |A2(λ1')|.
* Compound, eq 25: F = a_imm F_imm + a_let F_let + a_ver F_ver, the weights being the motivation.

An empty A2(λ1) scores 0 on all three (SPEC section 9).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

ATTRIBUTE_THRESHOLD = 0.3
"""A motif gets an attribute when its feature exceeds this (0.3 in the paper)."""


@dataclass(frozen=True)
class Motivation:
    """Weights of eq 25: (a_imm, a_let, a_ver), each ≥ 0, not all 0."""

    imminence: float
    lethality: float
    versatility: float

    def __post_init__(self) -> None:
        w = (self.imminence, self.lethality, self.versatility)
        if any(not np.isfinite(v) or v < 0 for v in w) or sum(w) == 0:
            raise ValueError(f"motivation: weights must be ≥ 0 and not all 0, got {w}")

    @property
    def weights(self) -> NDArray[np.float64]:
        return np.array([self.imminence, self.lethality, self.versatility])


PRESETS: dict[str, Motivation] = {
    # the start of a bout: act fast and keep options open (paper, section 3.2.3)
    "opening": Motivation(imminence=1.0, lethality=0.0, versatility=1.0),
    # the end of a bout: act fast and hurt (section 3.2.3)
    "closing": Motivation(imminence=1.0, lethality=1.0, versatility=0.0),
    # our reading of "safety" (Figure 4D): the parry after which most ripostes remain, with
    # some weight on reaching one soon
    "safe": Motivation(imminence=0.5, lethality=0.0, versatility=1.0),
}


def parse_motivation(text: str) -> Motivation:
    """``"imm=1,let=0,ver=1"`` (any order; missing weights are 0) or a preset name."""
    if text in PRESETS:
        return PRESETS[text]
    keys = {"imm": "imminence", "let": "lethality", "ver": "versatility"}
    values = {v: 0.0 for v in keys.values()}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, raw = part.partition("=")
        if not sep or name.strip() not in keys:
            raise ValueError(f"motivation: {part!r} is not imm=W, let=W or ver=W "
                             f"(or a preset: {', '.join(PRESETS)})")
        try:
            values[keys[name.strip()]] = float(raw)
        except ValueError:
            raise ValueError(f"motivation: {name.strip()}: {raw!r} is not a number") from None
    return Motivation(**values)


@dataclass(frozen=True)
class Fitness:
    """Features of every motif λ1 of D1, each ``(n,)``.

    Attributes:
        riposte_time: T(λ1), s (G_λ0(λ1) + T(λ1) when parry times were given); NaN where
            A2(λ1) is empty.
        n_attacks: |A2(λ1)|.
        mean_lethality: mean L over A2(λ1); NaN where empty.
        imminence, lethality, versatility: eqs 22–24, in [0, 1].
    """

    riposte_time: NDArray[np.float64]
    n_attacks: NDArray[np.int64]
    mean_lethality: NDArray[np.float64]
    imminence: NDArray[np.float64]
    lethality: NDArray[np.float64]
    versatility: NDArray[np.float64]

    def features(self) -> NDArray[np.float64]:
        """``(n, 3)``: imminence, lethality, versatility."""
        return np.stack([self.imminence, self.lethality, self.versatility], axis=-1)

    def compound(self, motivation: Motivation) -> NDArray[np.float64]:
        """Eq 25, ``(n,)``."""
        return self.features() @ motivation.weights

    def attributes(self, threshold: float = ATTRIBUTE_THRESHOLD) -> list[str]:
        """Per motif, the letters of the features above ``threshold``: "", "I", "IV", "ILV"..."""
        f = self.features() > threshold
        return ["".join(c for c, on in zip("ILV", row, strict=True) if on) for row in f]


def fitness(
    riposte_times: Sequence[NDArray[np.float64]],
    lethalities: Sequence[NDArray[np.float64]],
    parry_times: NDArray[np.float64] | None = None,
) -> Fitness:
    """Eqs 22–24 over the motifs of D1.

    Args:
        riposte_times: for each λ1, the arrival times G_λ1(λ2) (s) of the cells of A2(λ1).
        lethalities: for each λ1, L(λ2) of the same cells.
        parry_times: G_λ0(λ1) (s) per λ1: with it, imminence uses the whole chain's time.
    """
    n = len(riposte_times)
    if len(lethalities) != n:
        raise ValueError(f"lethalities: {len(lethalities)} entries for {n} motifs")
    sizes = np.array([len(t) for t in riposte_times], dtype=np.int64)
    t_min = np.array([float(np.min(t)) if len(t) else np.nan for t in riposte_times])
    if parry_times is not None:
        t_min = t_min + np.asarray(parry_times, dtype=float)
    mean_l = np.array([float(np.mean(v)) if len(v) else np.nan for v in lethalities])
    has = sizes > 0
    imm = np.zeros(n)
    ver = np.zeros(n)
    if has.any():
        t_max = np.nanmax(t_min[has])
        imm[has] = 1.0 - t_min[has] / t_max if t_max > 0 else 0.0
        ver[has] = sizes[has] / sizes.max()
    let = np.where(has, np.nan_to_num(mean_l), 0.0)
    return Fitness(riposte_time=t_min, n_attacks=sizes, mean_lethality=mean_l,
                   imminence=imm, lethality=let, versatility=ver)
