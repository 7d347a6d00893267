# A scene the shipped examples never show (issue 14 A): a thin blade sweeping once across the
# foil's region at 12 rad/s, its tip at ~5.4 m/s, ~16 cm per wave step on the r = 32 lattice
# (h_hand = 31 ms) — an object much faster than the wave.
name: fast-sweep
description: A blade sweeps once, fast, down across the foil's region, then leaves the plane.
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
      angular_velocity_rad_s: 12.0
      start_s: 0.3
      end_s: 0.5
