# The training distribution of cotransport_env/data/models/residual.zip (train/ars_residual.py; format: see
# train/runs/scenario_mix.py).  Every entry is paper_robust (sensor noise, 5 cm attachment
# perturbation, 0.1 m initial error) with another team size (N 6-16), attachment radius,
# payload mass, reference or disturbance.  Where the evaluation suites (cotransport_env/data/configs/suites) test a
# value, the training values sit beside it rather than on it (except the bounds N = 6 and 16),
# and the random courses use their own reference seeds.  `copies` weights how often an entry is
# drawn per iteration; N = 6 (hover at 91 % of f_max, where saturation episodes are rare and
# costly) has 4 of 20.
name: ars_mix
copies:
  - {base: paper_robust, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}, copies: 4}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 7, attachments.radius: 0.45}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 10, payload.mass: 2.2,
                                     payload.inertia: [0.187, 0.187, 0.374]}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 14, attachments.radius: 0.7}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 16, attachments.radius: 0.4}}
  - {base: paper_robust, overrides: {attachments.radius: 0.4}}
  - {base: paper_robust, overrides: {attachments.radius: 0.7}}
  - {base: paper_robust, overrides: {payload.mass: 1.7, payload.inertia: [0.1445, 0.1445, 0.289]}}
  - {base: paper_robust, overrides: {payload.mass: 2.2, payload.inertia: [0.187, 0.187, 0.374]}}
  - {base: paper_robust, overrides: {reference.name: random, reference.scale: 1.0,
                                     reference.height: 0.2, reference.period: 10.0,
                                     reference.seed: 7001}}
  - {base: paper_robust, overrides: {reference.name: circle, reference.scale: 0.8,
                                     reference.period: 12.0, reference.height: 0.1}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.3, -0.2, 0.0],
                                     disturbances.gust_std: 0.4,
                                     disturbances.gust_time_constant: 1.0}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [-0.4, 0.4, 0.0],
                                     disturbances.gust_std: 0.5,
                                     disturbances.gust_time_constant: 0.7}}
  - {base: hard, copies: 2}
validation:                      # validation seeds 900 000 + k
  - {base: paper_robust}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 12, attachments.radius: 0.6}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.35, 0.25, 0.0],
                                     disturbances.gust_std: 0.45,
                                     disturbances.gust_time_constant: 1.0}}
  - {base: hard}
