"""`make demo`: run the main job of the system with the parts that exist so far.

Today that is the shared limb model: the settings are read, the limb's forward and inverse
kinematics (eq 16) are exercised and a workspace figure is written. The full demo — the Avatar in
virtual mode and the brain computing and executing the parry–riposte strategy — replaces this
once the brain's strategies and the Avatar server exist.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from brain.plots import limb_figure
from protocol.kinematics import forward, inverse
from protocol.settings import load_settings, resolve_settings_path

OUT = Path("out")


def main() -> int:
    print("demo: the end-to-end parry-riposte demo is not built yet; "
          "this run shows the limb model that both sides share.")
    path = resolve_settings_path(None)
    settings = load_settings(path)
    limb = settings.limb_model()
    home = np.array(settings.home())
    pose = forward(limb, home)
    print(f"demo: settings {path}; home hand at ({pose.hand[0]:+.3f}, {pose.hand[1]:+.3f}) m, "
          f"tip at ({pose.tip[0]:+.3f}, {pose.tip[1]:+.3f}) m")
    # a lunge: the hand moves in a straight line from home towards the opponent
    target = np.array([0.28, 0.05])
    hands = pose.hand + np.linspace(0, 1, 6)[:, None] * (target - pose.hand)
    q = inverse(limb, hands, np.linspace(home[2], 0.0, 6), field="lunge")
    back = forward(limb, q).hand
    print(f"demo: IK of a 6-point lunge, FK round-trip error {np.abs(back - hands).max():.2e} m")
    fig = limb_figure(limb, q, OUT / "limb.png", title="a lunge by inverse kinematics (eq 16)")
    print(f"demo: figure written to {fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
