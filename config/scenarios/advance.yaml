# Footwork: the opponent stands 10 cm beyond the foil's reach; the subject advances 20 cm on
# its wheeled base between 0.2 s and 0.6 s, and the target comes into reach.
name: advance
description: A motionless opponent out of reach at rest, reachable after an advance.
limb:
  settings: ../virtual.toml
start:
  joints_rad: [-0.9, 2.0, 0.59]
speeds:
  hand_m_s: 1.0
  wrist_rad_s: 6.0
lattice: {r: 32, k: 32}
horizon_s: 1.0
objects:
  body:
    x_m: [0.85, 1.09]
    y_m: [-1.40, 0.35]
footwork:
  frames:
    - {t_s: 0.2, offset_m: 0.0}
    - {t_s: 0.6, offset_m: 0.2}
