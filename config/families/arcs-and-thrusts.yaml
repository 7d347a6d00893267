# A family of situations for the semantic memory (brain memory learn-family): the opponent's
# attack drawn from the generator of brain/opponents.py, on the subject's side of
# parry-riposte.yaml (limb, start en garde, speeds, lattice r = K = 32).
# Situation i is always the same scenario (seeded by seed and i), named arcs-and-thrusts/0000i.
name: arcs-and-thrusts
description: circular attacks from above and from below and straight thrusts, at drawn speeds,
  start times and blade lengths, the body standing, stepping in or stepping back
base: ../scenarios/parry-riposte.yaml
seed: 2026
mix:                     # how often each kind of attack is drawn (weights)
  arc-above: 2
  arc-below: 1
  thrust: 1
ranges:                  # uniform draws; any key left out keeps the generator's default
  arc_speed_rad_s: [0.4, 1.2]      # the blade's angular velocity about its pivot
  thrust_speed_m_s: [0.15, 0.4]    # a thrust's speed towards the subject
  attack_start_s: [0.3, 1.0]       # when the blade enters the plane
  blade_length_m: [0.4, 0.55]
  pivot_jitter_m: 0.05             # the pivot's offset from the opponent's hand, each axis
  body_front_m: [0.72, 0.80]       # the body's front, from the subject's shoulder
  body_step_m: [0.03, 0.08]        # a step in or back, when the body steps
