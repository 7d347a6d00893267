# Nothing in the plane: the map is the subject's reachable hand-space and its travel times.
name: empty
description: An empty scene.
limb:
  settings: ../virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 3.0
