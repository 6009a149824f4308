name: paper_robust
payload:
  mass: 2.0
  inertia:
  - 0.17
  - 0.17
  - 0.34
  gravity: 9.8
  disc_thickness: 0.1
  disc_margin: 0.0
quadrotor:
  rotor_layout: x
  moment_arm: 0.1414
  yaw_coefficient: 0.02
  f_max: 0.9
  motor_time_constant: 0.0
attachments:
  num_quadrotors: 8
  layout: ring
  radius: 0.5
  phase: 0.0
  points: []
  angle_jitter: 0.0
  radius_spread: []
  random_hover_limit: 0.9
  perturbation_radius: 0.05
gains:
  kp: 4.0
  kv: 6.0
  kR: 15.0
  kw: 8.0
allocation:
  method: analytic
  solver: osqp
sim:
  control_dt: 0.01
  physics_substeps: 5
  max_steps: 2000
noise:
  position: 0.02
  velocity: 0.01
  euler: 0.003
  body_rate: 0.001
disturbances:
  mass_error: 0.0
  inertia_error: 0.0
  com_offset: 0.0
  com_offset_mode: disc
  wind_force:
  - 0.0
  - 0.0
  - 0.0
  gust_std: 0.0
  gust_time_constant: 1.0
reference:
  name: figure_eight
  scale: 1.0
  period: 10.0
  height: 0.2
  seed: 0
initial:
  position_error: 0.1
  position_error_mode: sphere
  attitude_error: 0.0
env:
  action_mode: residual
  residual_scale: 0.3
  alive_bonus: 1.0
  position_weight: 1.0
  attitude_weight: 0.5
  effort_weight: 0.1
  termination_penalty: 10.0
  ground_z: 0.0
  tilt_limit: 1.0
  tube_radius: 1.0
  nonfinite_action: raise
obstacles: []
