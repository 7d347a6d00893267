# A scene the shipped examples never show (issue 14 B): the opponent's body stands at the edge
# of reach (its front 5 cm inside the straight limb's 0.75 m), so only the nearly straight arm
# touches it, where the kinematics is singular and the hulls over-inflate most.
name: edge-of-reach
description: The opponent stands still, its front at the edge of the foil's reach; no blade.
limb:
  settings: ../../../config/virtual.toml
start:
  joints_rad: [-0.9, 2.0, 1.03]
speeds:
  hand_m_s: 0.3
  wrist_rad_s: 2.0
lattice: {r: 32, k: 32}
horizon_s: 2.5
objects:
  body:
    x_m: [0.70, 0.94]
    y_m: [-1.40, 0.35]
