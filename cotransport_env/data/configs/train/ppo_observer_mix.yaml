# The training distribution of train/ppo_residual.py's default recipe (a residual on the wrench
# observer, --base observer): where the observer is weakest (layouts off the ring: jittered
# angles, spread radii, random layouts; teams near saturation) plus enough of the ring cells it
# already flies well for the residual to learn to leave them alone.  The values sit beside those
# of the stress suite (cotransport_env/data/configs/suites/stress.yaml), not on them.  One base
# controller serves every copy (train/runs/scenario_mix.py), so the saturated teams are heavier
# payloads at the shared f_max (0.9 N) rather than the suite's lower f_max: N = 5 with 1.72 kg
# hovers at 93.6 % (the suite's n5_saturated: 94.2 %), N = 6 with 2.05 kg at 93.0 % (n6: 95.0 %),
# N = 8 with 2.7 kg at 91.9 %.
name: ppo_observer_mix
copies:
  - {base: paper_robust, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 12, attachments.radius: 0.65}}
  - {base: paper_robust, overrides: {payload.mass: 1.7, payload.inertia: [0.1445, 0.1445, 0.289]}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.3, -0.2, 0.0],
                                     disturbances.gust_std: 0.4,
                                     disturbances.gust_time_constant: 1.0}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [-0.4, 0.2, 0.0]}}
  - {base: paper_robust, overrides: {disturbances.com_offset: 0.04}}
  - {base: hard}
  - {base: paper_robust, overrides: {attachments.angle_jitter: 0.2}, copies: 2}
  - {base: paper_robust, overrides: {attachments.angle_jitter: 0.4}, copies: 2}
  - {base: paper_robust, overrides: {attachments.radius_spread: [0.35, 0.75]}, copies: 2}
  - {base: paper_robust, overrides: {attachments.radius_spread: [0.28, 0.82]}, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6,
                                     attachments.radius_spread: [0.35, 0.7]}}
  - {base: paper_robust, overrides: {attachments.layout: random,
                                     attachments.radius_spread: [0.35, 0.75]}, copies: 3}
  - {base: paper_robust, overrides: {attachments.layout: random,
                                     attachments.radius_spread: [0.28, 0.82]}, copies: 3}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 5, payload.mass: 1.72,
                                     payload.inertia: [0.1462, 0.1462, 0.2924]}, copies: 3}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6, payload.mass: 2.05,
                                     payload.inertia: [0.17425, 0.17425, 0.3485]}, copies: 3}
  - {base: paper_robust, overrides: {payload.mass: 2.7, payload.inertia: [0.2295, 0.2295, 0.459]}}
# Validation leaves the random layouts out: a few of their episodes crash, and one crash moves
# a cell's score by more than a residual's gain everywhere else, so that the pooled interval of
# the confirmation (train.ppo.callbacks) could prove nothing.
validation:                      # validation seeds 900 000 + k
  - {base: paper_robust}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.35, 0.25, 0.0],
                                     disturbances.gust_std: 0.45,
                                     disturbances.gust_time_constant: 1.0}}
  - {base: paper_robust, overrides: {attachments.angle_jitter: 0.35}}
  - {base: paper_robust, overrides: {attachments.radius_spread: [0.32, 0.78]}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 5, payload.mass: 1.73,
                                     payload.inertia: [0.14705, 0.14705, 0.2941]}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6, payload.mass: 2.08,
                                     payload.inertia: [0.1768, 0.1768, 0.3536]}}
