# Parry, advance, riposte: the parry-riposte situation with the opponent's body out of reach.
# The opponent attacks with the blade exactly as in parry-riposte.yaml (its hand and the arc of
# its foil unchanged), but its body stands 15 cm farther back: at least 8 cm beyond the foil's
# reach (0.75 m from the shoulder) at every instant, parried or not. The subject advances
# 15 cm on its wheeled base between 0.8 s and 1.8 s — through the parry — and the body comes
# into reach for the riposte.
# The advance is 0.15 m/s, which the Avatar's base (max_accel_m_s2 0.5 in virtual.toml) follows
# within 5.6 mm (ramps of 0.3 s centred on the script's corners; `brain run` drives it).
# Coordinates in metres relative to the subject's shoulder at rest: x1 towards the opponent,
# x2 up. The lattice is coarser than parry-riposte's (r = K = 24), for a quicker plan.
name: advance-riposte
description: The opponent's blade attacks as in parry-riposte, its body out of reach; the
  subject advances during the parry and ripostes once the body is in reach.
limb:
  settings: ../virtual.toml      # upper arm 0.15 m, forearm 0.15 m, foil 0.45 m
start:
  joints_rad: [-0.9, 2.0, 1.03]  # en garde, as in parry-riposte
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 24, k: 24}
horizon_s: 4.0
objects:
  body:
    x_m: [0.89, 1.13]            # parry-riposte's body, 15 cm farther
    y_m: [-1.40, 0.35]
    motion:                      # a step forward of 6 cm, as in parry-riposte
      kind: keyframes
      frames:
        - {t_s: 0.0, offset_m: [0.0, 0.0]}
        - {t_s: 1.0, offset_m: [-0.06, 0.0]}
        # held to the end of the footwork (the same offset: the body stands still from 1.0 s)
        - {t_s: 1.8, offset_m: [-0.06, 0.0]}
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
footwork:                        # the subject's advance on its base, 0.15 m/s
  frames:
    - {t_s: 0.8, offset_m: 0.0}
    - {t_s: 1.8, offset_m: 0.15}
