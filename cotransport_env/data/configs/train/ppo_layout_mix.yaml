# Tried for train/ppo_residual.py (session 9, cotransport_env/data/models/README.md, the PPO section): every entry of
# ars_stress_mix.yaml plus layouts off the ring (jittered angles, spread radii), beside the
# stress suite's ring_jitter and ring_spread cells (cotransport_env/data/configs/suites/stress.yaml), not on them.
name: ppo_layout_mix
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
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.25, 0.1, 0.0]}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [-0.4, 0.2, 0.0]}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.0, -0.35, 0.15]}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.15, 0.3, -0.2]}}
  - {base: paper_robust, overrides: {disturbances.com_offset: 0.04}}
  - {base: paper_robust, overrides: {payload.mass: 2.55, payload.inertia: [0.21675, 0.21675, 0.4335]}}
  - {base: paper_robust, overrides: {attachments.angle_jitter: 0.2}, copies: 2}
  - {base: paper_robust, overrides: {attachments.angle_jitter: 0.4}, copies: 2}
  - {base: paper_robust, overrides: {attachments.radius_spread: [0.35, 0.75]}, copies: 2}
  - {base: paper_robust, overrides: {attachments.radius_spread: [0.3, 0.7]}, copies: 2}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6, attachments.radius_spread: [0.35, 0.7]}}
validation:                      # validation seeds 900 000 + k
  - {base: paper_robust}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 12, attachments.radius: 0.6}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.35, 0.25, 0.0],
                                     disturbances.gust_std: 0.45,
                                     disturbances.gust_time_constant: 1.0}}
  - {base: hard}
  - {base: paper_robust, overrides: {disturbances.wind_force: [0.35, -0.15, 0.0]}}
  - {base: paper_robust, overrides: {disturbances.wind_force: [-0.1, 0.2, 0.25]}}
  - {base: paper_robust, overrides: {attachments.angle_jitter: 0.35}}
  - {base: paper_robust, overrides: {attachments.radius_spread: [0.32, 0.78]}}
