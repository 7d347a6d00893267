# Parries that differ in how dangerous their ripostes are (the paper's "more/less dangerous"
# parries and the "low lethality" strategy of Figure 5B; issue 14, item 4).
# The parry-riposte bout, with two changes that make the ripostes' features differ over D1:
# * lethality is high only in a narrow band (the chest, 55-75 % of the body's height) and low
#   elsewhere, so that the mean L over A2(λ1) depends on where the riposte from λ1 can land;
# * each map looks only 0.9 s ahead, and the parried opponent steps back quickly, so that a
#   parry far from the body leaves few attack cells within reach (low versatility) and a parry
#   close to it many.
name: dangerous-ripostes
description: Circular attack parried anywhere along its path; ripostes differ in lethality
  and versatility.
limb:
  settings: ../virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 0.9
objects:
  body:
    x_m: [0.74, 0.98]
    y_m: [-1.40, 0.35]
    lethality: [[0.0, 0.0], [0.45, 0.05], [0.55, 1.0], [0.75, 1.0], [0.85, 0.05], [1.0, 0.1]]
    motion:
      kind: keyframes
      frames:
        - {t_s: 0.0, offset_m: [0.0, 0.0]}
        - {t_s: 1.0, offset_m: [-0.06, 0.0]}
  blade:
    shape: segment
    points_m: [[0.62, 0.15], [0.22, 0.45]]
    window_s: [0.3, 2.3]
    motion:
      kind: arc
      pivot_m: [0.62, 0.15]
      angular_velocity_rad_s: 0.6
      start_s: 0.3
      end_s: 2.3
after_parry:
  blade_exit_s: 0.0
  body_motion:
    kind: keyframes
    frames:
      - {t_s: 0.0, offset_m: [0.0, 0.0]}
      - {t_s: 0.5, offset_m: [0.06, 0.0]}
