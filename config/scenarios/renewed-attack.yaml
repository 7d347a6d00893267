# A renewed attack: the parry-riposte bout, but 0.5 s after each parry the opponent attacks
# again with the same circular motion of the foil (a remise). The subject can riposte at once
# (d1 -> a2), or parry the renewed attack too and riposte after it (d1 -> d2 -> a3).
name: renewed-attack
description: Opponent steps forward and attacks with a circular motion of the foil; after
  each parry it withdraws the blade, steps back, and attacks again in the same way.
limb:
  settings: ../virtual.toml      # upper arm 0.15 m, forearm 0.15 m, foil 0.45 m
start:
  joints_rad: [-0.9, 2.0, 1.03]  # en garde: hand at (0.24, -0.08) m, foil 45° down-forward
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 4.0
objects:
  body:
    x_m: [0.74, 0.98]            # front and back of the opponent's body
    y_m: [-1.40, 0.35]           # feet on the floor, top of the head
    # lethality: default, 0 at the feet, 1 at the neck (85 % of the height), 0.4 at the top
    motion:                      # a step forward of 6 cm
      kind: keyframes
      frames:
        - {t_s: 0.0, offset_m: [0.0, 0.0]}
        - {t_s: 1.0, offset_m: [-0.06, 0.0]}
  blade:
    shape: segment
    points_m: [[0.62, 0.15], [0.22, 0.45]]   # the opponent's hand, then the tip (0.5 m)
    window_s: [0.6, 2.6]
    motion:                      # circular attack: 0.6 rad/s counter-clockwise about the hand
      kind: arc
      pivot_m: [0.62, 0.15]
      angular_velocity_rad_s: 0.6
      start_s: 0.6
      end_s: 2.6
after_parry:
  blade_exit_s: 0.0              # the parried blade is deflected out of the plane at once
  body_motion:                   # and the opponent steps back 3 cm
    kind: keyframes
    frames:
      - {t_s: 0.0, offset_m: [0.0, 0.0]}
      - {t_s: 1.0, offset_m: [0.03, 0.0]}
  renewal_s: 0.5                 # and attacks again, as before, 0.5 s after each parry
