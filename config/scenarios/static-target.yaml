# A motionless opponent without a blade: only attack actions exist.
name: static-target
description: The opponent stands still within reach of the foil; no blade.
limb:
  settings: ../virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 3.0
objects:
  body:
    x_m: [0.66, 0.90]
    y_m: [-1.40, 0.35]
