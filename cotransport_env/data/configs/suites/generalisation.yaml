# What a policy trained on one course meets elsewhere: other team sizes, attachment radii,
# payload masses, references and stronger wind.  Every cell is paper_robust (sensor noise,
# 5 cm attachment perturbation, 0.1 m initial error) plus the overrides listed; the hover
# fraction m g / (4 N f_max) of each cell is checked by train/evaluate.py (must stay < 1).
# Seeds: episode k of every cell uses seed 100000 + k (see train/evaluate.py for the seed table).
name: generalisation
description: paper_robust with other N, radii, masses, references and stronger wind
episodes: 50
steady_fraction: 0.5
settle_threshold: 0.02
cells:
  n6:                            # hover at 91 % of f_max: little thrust margin left
    base: paper_robust
    overrides: {attachments.num_quadrotors: 6}
  n12:
    base: paper_robust
    overrides: {attachments.num_quadrotors: 12}
  n16:
    base: paper_robust
    overrides: {attachments.num_quadrotors: 16}
  radius_0.35m:                  # less torque authority from the attachment lever arms
    base: paper_robust
    overrides: {attachments.radius: 0.35}
  radius_0.8m:
    base: paper_robust
    overrides: {attachments.radius: 0.8}
  mass_1.6kg:                    # the known payload changes; J scales with m (same shape)
    base: paper_robust
    overrides: {payload.mass: 1.6, payload.inertia: [0.136, 0.136, 0.272]}
  mass_2.3kg:                    # hover at 78 % of f_max
    base: paper_robust
    overrides: {payload.mass: 2.3, payload.inertia: [0.1955, 0.1955, 0.391]}
  circle:                        # radius 1 m, 10 s per lap, 0.2 m vertical oscillation
    base: paper_robust
    overrides: {reference.name: circle, reference.scale: 1.0, reference.period: 10.0,
                reference.height: 0.2}
  waypoints:                     # min-snap through the six Fig. 5 waypoints, Algorithm 1 times
    base: paper_robust           # (24.6 s); 26 s episodes fly the whole course
    overrides: {reference.name: fig5, sim.max_steps: 2600}
  random:                        # random min-snap courses (trajectory.random_course): speed
    base: paper_robust           # <= 0.8 m/s, acceleration <= 0.8 m/s^2, waypoints within
    overrides: {reference.name: random, reference.scale: 1.0, reference.height: 0.2,
                reference.period: 10.0}
    references: 10               # 10 courses, 5 episodes each; course g: reference.seed =
                                 # the seed of its first episode
  wind:                          # 2.5x hard's mean wind, 2x its gusts (per axis)
    base: paper_robust
    overrides: {disturbances.wind_force: [0.5, 0.3, 0.0], disturbances.gust_std: 0.6,
                disturbances.gust_time_constant: 1.0}
