# A scene the brain has never seen, for re-planning while a chain streams (issue 16 parts 2
# and 6): parry-riposte's circular attack, which swings faster once it is under way. The
# blade turns about the opponent's hand at 0.6 rad/s from 0.6 s, as shipped, then at 1.0 rad/s
# from 1.0 s: a prediction fitted on its first frames (detected at ~0.66 s) has it ~0.4 s
# late, and the parry planned on it meets the blade well before its planned instant (measured
# without re-planning: planned 2.167 s, happened 2.040 s, no riposte).
name: feint
description: A circular attack that swings faster once it is under way.
limb:
  settings: ../../../config/virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 4.0
objects:
  body:
    x_m: [0.74, 0.98]
    y_m: [-1.40, 0.35]
    motion:                      # a step forward of 6 cm, as shipped
      kind: keyframes
      frames:
        - {t_s: 0.0, offset_m: [0.0, 0.0]}
        - {t_s: 1.0, offset_m: [-0.06, 0.0]}
  blade:
    shape: segment
    points_m: [[0.62, 0.15], [0.22, 0.45]]
    window_s: [0.6, 2.6]
    motion:                      # about the hand: 0.6 rad/s, then 1.0 rad/s from 1.0 s
      kind: keyframes
      pivot_m: [0.62, 0.15]
      frames:
        - {t_s: 0.6, angle_rad: 0.0}
        - {t_s: 1.0, angle_rad: 0.24}
        - {t_s: 2.6, angle_rad: 1.84}
after_parry:
  blade_exit_s: 0.0
  body_motion:
    kind: keyframes
    frames:
      - {t_s: 0.0, offset_m: [0.0, 0.0]}
      - {t_s: 1.0, offset_m: [0.03, 0.0]}
