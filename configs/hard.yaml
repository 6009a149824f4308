# paper_robust plus what the robots do not know (our choices, moderate so that the paper's
# controller still flies; measured in tests/test_env_scenarios.py and the issue-3 report):
# +-5 % mass, +-10 % per principal inertia, centre of mass up to 2 cm off, a 0.2 N mean wind
# with 0.3 N (1 s) Ornstein-Uhlenbeck gusts per axis, and 20 ms first-order motor lag.
name: hard
payload:
  mass: 2.0                      # kg, Sec. VI
  inertia: [0.17, 0.17, 0.34]    # kg m^2, Sec. VI (the authors' code uses m/12, m/12, m/6)
  gravity: 9.8                   # m/s^2, authors' code
quadrotor:
  rotor_layout: x                # eq. (1); "+" is the authors' code
  moment_arm: 0.1414             # m, r of eq. (1): the authors' 0.2 m rotor arm on the diagonal (0.2/sqrt 2)
  yaw_coefficient: 0.02          # m, c of eq. (1), authors' code
  f_max: 0.9                     # N per rotor, Sec. VI (>= 6 quadrotors needed to hover)
  motor_time_constant: 0.02      # s, first-order motor lag (typical small brushless rotor)
attachments:
  num_quadrotors: 8              # Sec. VI
  layout: ring
  radius: 0.5                    # m, nominal attachment distance, Sec. VI
  phase: 0.0                     # rad
  perturbation_radius: 0.05      # m, uniform in a disc, Sec. VI
gains:                           # on the total wrench, authors' code
  kp: 4.0
  kv: 6.0
  kR: 15.0
  kw: 8.0
allocation:
  method: analytic               # closed form of eqs. (17)-(25); "qp" solves them with OSQP
  solver: osqp
sim:
  control_dt: 0.01               # s, 100 Hz control (not given by the paper; our choice)
  physics_substeps: 5            # RK4 at 500 Hz (our choice; halving it changes errors < 1e-6 m)
  max_steps: 2000                # 20 s episodes
noise:                           # standard deviations per robot, authors' code
  position: 0.02                 # m
  velocity: 0.01                 # m/s
  euler: 0.003                   # rad
  body_rate: 0.001               # rad/s
disturbances:
  mass_error: 0.05              # relative, true m = m (1 + U(-0.05, 0.05)); no integral action,
                                # so z settles off by up to 0.05 m g / k_p = 0.25 m
  inertia_error: 0.1            # relative, per diagonal entry
  com_offset: 0.02              # m, uniform in a disc in x-y
  wind_force: [0.2, 0.0, 0.0]   # N, constant, inertial
  gust_std: 0.3                 # N, stationary std per axis
  gust_time_constant: 1.0       # s
reference:
  name: figure_eight             # smooth 3D figure-eight (the paper's FMT* course is not published)
  scale: 1.0                     # m, half-width of the figure-eight
  period: 10.0                   # s per lap
  height: 0.2                    # m, vertical oscillation amplitude (makes the path 3D)
initial:
  position_error: 0.1            # m, Sec. VI
  attitude_error: 0.0            # rad
env:                             # the RL task (cotransport_env.env documents the formulas)
  action_mode: thrust            # "thrust": a in [-1, 1]^4 -> f in [0, f_max]; "residual": on the controller
  residual_scale: 0.1            # N per rotor at |a| = 1 (residual mode), ~1/3 of hover thrust
  alive_bonus: 1.0               # per step
  position_weight: 1.0           # 1/m, times |e_p|
  attitude_weight: 0.5           # times |e_R|
  effort_weight: 0.1             # times mean ((f - f_hover) / f_max)^2
  termination_penalty: 10.0      # once, at a termination
  ground_z: 0.0                  # m, z down: the payload is on the ground when z >= 0
  tilt_limit: 1.0                # rad (57 deg) between body and inertial z axes
  tube_radius: 1.0               # m, largest tolerated |e_p|
  nonfinite_action: raise        # "raise" or "replace" (NaN/inf -> 0, counted in infos)
