# A scene the shipped examples never show (issue 14 B): the opponent's blade rises from below
# into the subject's forearm (a clockwise arc about the opponent's hand), where the shipped
# attacks all come down on it. On the hulls every parry of D1 with a riposte touched the blade
# only with its box, its centre 1-8 cm away, and no chain executed.
name: rising-blade
description: The opponent's blade rises from below into the forearm; once parried it leaves the plane.
limb:
  settings: ../../../config/virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 3.0
objects:
  body:
    x_m: [0.70, 0.94]
    y_m: [-1.40, 0.35]
  blade:
    shape: segment
    points_m: [[0.70, -0.30], [0.68, -0.80]]   # the opponent's hand, then the tip (0.5 m), down
    window_s: [0.3, 1.5]
    motion:                      # rising: 1 rad/s clockwise about the hand, the tip going up
      kind: arc
      pivot_m: [0.70, -0.30]
      angular_velocity_rad_s: -1.0
      start_s: 0.3
      end_s: 1.5
after_parry:
  blade_exit_s: 0.0
