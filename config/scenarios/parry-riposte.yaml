# The paper's parry-riposte situation (Figures 3 and 5).
# The opponent steps forward and makes a circular attack with the foil: the blade swings about
# the opponent's hand, its tip coming down on the subject's forearm. Once parried, the blade
# leaves the plane and the opponent steps back.
# Coordinates in metres relative to the subject's shoulder: x1 towards the opponent, x2 up.
name: parry-riposte
description: Opponent steps forward and attacks with a circular motion of the foil; once
  parried it withdraws the blade and steps back.
limb:
  settings: ../virtual.toml      # upper arm 0.15 m, forearm 0.15 m, foil 0.45 m
start:
  joints_rad: [-0.9, 2.0, 0.59]  # en garde: hand at (0.24, -0.08) m, foil pointing down-forward
speeds:
  hand_m_s: 1.0
  wrist_rad_s: 6.0
lattice: {r: 32, k: 32}
horizon_s: 1.2
objects:
  body:
    x_m: [0.68, 0.92]            # front and back of the opponent's body
    y_m: [-1.40, 0.35]           # feet on the floor, top of the head
    # lethality: default, 0 at the feet, 1 at the neck (85 % of the height), 0.4 at the top
    motion:                      # a step forward of 6 cm
      kind: keyframes
      frames:
        - {t_s: 0.0, offset_m: [0.0, 0.0]}
        - {t_s: 0.3, offset_m: [-0.06, 0.0]}
  blade:
    shape: segment
    points_m: [[0.62, 0.15], [0.22, 0.45]]   # the opponent's hand, then the tip (0.5 m)
    window_s: [0.2, 0.8]
    motion:                      # circular attack: 2 rad/s counter-clockwise about the hand
      kind: arc
      pivot_m: [0.62, 0.15]
      angular_velocity_rad_s: 2.0
      start_s: 0.2
      end_s: 0.8
after_parry:
  blade_exit_s: 0.0              # the parried blade is deflected out of the plane at once
  body_motion:                   # and the opponent steps back 5 cm
    kind: keyframes
    frames:
      - {t_s: 0.0, offset_m: [0.0, 0.0]}
      - {t_s: 0.3, offset_m: [0.05, 0.0]}
