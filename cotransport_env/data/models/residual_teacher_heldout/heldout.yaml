name: heldout
description: issue 29 item 3's held-out check (cells of the stress and paper suites)
episodes: 20
steady_fraction: 0.5
settle_threshold: 0.02
cells:
  paper_robust: {base: paper_robust}
  n5_saturated:
    base: paper_robust
    overrides: {attachments.num_quadrotors: 5, quadrotor.f_max: 1.04}
  n6_saturated:
    base: paper_robust
    overrides: {attachments.num_quadrotors: 6, quadrotor.f_max: 0.86}
  ring_jitter:
    base: paper_robust
    overrides: {attachments.angle_jitter: 0.3}
  ring_spread:
    base: paper_robust
    overrides: {attachments.radius_spread: [0.3, 0.8]}
  random_layout:
    base: paper_robust
    overrides: {attachments.layout: random, attachments.radius_spread: [0.3, 0.8]}
