# The paper's nominal scenario (Wang et al., ICRA 2018, Sec. VI): 8 quadrotors on a 2 kg
# assembly, centro-symmetric ring, perfect sensing, no disturbances.
name: paper_8quad
payload:
  mass: 2.0                      # kg, Sec. VI
  inertia: [0.17, 0.17, 0.34]    # kg m^2, Sec. VI (the authors' code uses m/12, m/12, m/6)
  gravity: 9.8                   # m/s^2, authors' code
quadrotor:
  rotor_layout: x                # eq. (1); "+" is the authors' code
  moment_arm: 0.1414             # m, r of eq. (1): the authors' 0.2 m rotor arm on the diagonal (0.2/sqrt 2)
  yaw_coefficient: 0.02          # m, c of eq. (1), authors' code
  f_max: 0.9                     # N per rotor, Sec. VI (>= 6 quadrotors needed to hover)
  motor_time_constant: 0.0       # s, ideal motors (the paper models none)
attachments:
  num_quadrotors: 8              # Sec. VI
  layout: ring
  radius: 0.5                    # m, nominal attachment distance, Sec. VI
  phase: 0.0                     # rad
  angle_jitter: 0.0              # rad, per-episode angle draws (configs/suites/stress.yaml)
  radius_spread: []              # m, [min, max] per-episode radius draws; [] for none
  random_hover_limit: 0.9        # layout "random" only: redraw until hover needs <= 0.9 f_max
  perturbation_radius: 0.0       # m (paper_robust: 0.05)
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
noise:                           # none in the nominal case; the authors' levels are in paper_robust
  position: 0.0
  velocity: 0.0
  euler: 0.0
  body_rate: 0.0
disturbances:
  mass_error: 0.0
  inertia_error: 0.0
  com_offset: 0.0
  com_offset_mode: disc          # "disc" (uniform in it) or "circle" (fixed magnitude)
  wind_force: [0.0, 0.0, 0.0]
  gust_std: 0.0
  gust_time_constant: 1.0
reference:
  name: figure_eight             # smooth 3D figure-eight (the paper's FMT* course is not published)
  scale: 1.0                     # m, half-width of the figure-eight
  period: 10.0                   # s per lap
  height: 0.2                    # m, vertical oscillation amplitude (makes the path 3D)
initial:
  position_error: 0.0            # m (paper_robust: 0.1, Sec. VI)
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
