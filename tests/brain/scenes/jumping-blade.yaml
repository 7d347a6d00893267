# Adversarial for the lazy labels (tests/brain/test_lazy_labels.py): the fast-sweep blade at
# 40 rad/s, its tip ~18 m/s: it jumps several cells per wave step at any r, and crosses
# the foil's region in ~60 ms.
name: jumping-blade
description: A blade sweeps across the foil's region at 40 rad/s (tip ~18 m/s), many cells per wave step.
limb:
  settings: ../../../config/virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 1.2
objects:
  body:
    x_m: [0.74, 0.98]
    y_m: [-1.40, 0.35]
  blade:
    shape: segment
    points_m: [[0.62, 0.15], [0.22, 0.45]]
    window_s: [0.3, 0.5]
    motion:
      kind: arc
      pivot_m: [0.62, 0.15]
      angular_velocity_rad_s: 40.0
      start_s: 0.3
      end_s: 0.5
