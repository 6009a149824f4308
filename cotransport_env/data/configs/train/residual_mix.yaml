# A training distribution for the residual (train/runs/scenario_mix.py for the format).  NOT the one
# of cotransport_env/data/models/residual.zip nor of residual_ppo_gated.zip: in the runs of cotransport_env/data/models/README.md training on it made the validation
# error worse than the integral base alone (open problem, see there).
# Every entry is paper_robust (sensor noise, 5 cm attachment perturbation, 0.1 m initial error)
# with other team sizes (N 6-16), attachment radii, payload masses, references and wind; where
# the evaluation suites (cotransport_env/data/configs/suites) test a value, the training values sit beside it rather
# than on it (except the bounds N = 6 and 16), and the random courses use their own seeds.
name: residual_mix
# The reward of every training copy: with the integral base the steady position error is a few
# mm, where the default attitude term (0.5 |e_R|) outweighs the position term (|e_p| / m) and a
# first run (lr 1e-3, default reward) learned to level the payload at the expense of position
# (validation RMS 27 -> 50-60 mm in 4.5 M steps).  The RMS of |e_p| is what is evaluated.
overrides: {env.attitude_weight: 0.05}
copies:
  - {base: paper_robust, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 7}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 10}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 14}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 16}}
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
  - {base: hard}
validation:                      # besides --config (paper_robust): the thin-margin team
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
