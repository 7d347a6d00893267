# Figure 3D of the paper: the attack goes around the opponent's foil.
# The static-target bout, but the opponent keeps its blade still in front of its body, hand high
# and tip low (a low guard), covering the part of the body that the direct lunge of the
# static-target scenario reaches: the map's attack set A is reached by moving the foil around
# the blade, over its hand (issue 14, item 6).
# Coordinates in metres relative to the subject's shoulder: x1 towards the opponent, x2 up.
name: around-the-blade
description: The opponent holds its blade still across the line; the attack must go around it.
limb:
  settings: ../virtual.toml      # upper arm 0.15 m, forearm 0.15 m, foil 0.45 m
start:
  joints_rad: [-0.9, 2.0, 1.03]  # en garde: hand at (0.24, -0.08) m, foil 45° down-forward
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 3.0
objects:
  body:
    x_m: [0.66, 0.90]            # as in static-target
    y_m: [-1.40, 0.35]
  blade:
    shape: segment
    points_m: [[0.63, 0.02], [0.61, -0.50]]    # the opponent's hand, then the tip
    window_s: [0.0, 3.0]                       # held still for the whole bout
