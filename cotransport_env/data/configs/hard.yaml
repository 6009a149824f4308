# paper_robust plus what the robots do not know (our choices, moderate so that the paper's
# controller still flies; measured in tests/test_env_scenarios.py): +-5 % mass, +-10 % per
# principal inertia (redrawn until J can exist: sim.episodes.draw_inertia), centre of mass up to 2 cm off, a 0.2 N mean wind with 0.3 N (1 s)
# Ornstein-Uhlenbeck gusts per axis, and 20 ms first-order motor lag.
base: paper_robust
quadrotor:
  motor_time_constant: 0.02      # s, first-order motor lag (typical small brushless rotor)
disturbances:
  mass_error: 0.05               # relative, true m = m (1 + U(-0.05, 0.05)); without integral
                                 # action z settles off by up to 0.05 m g / k_p = 0.25 m
  inertia_error: 0.1             # relative, per diagonal entry, triangle inequalities kept
  com_offset: 0.02               # m, uniform in a disc in x-y
  wind_force: [0.2, 0.0, 0.0]    # N, constant, inertial
  gust_std: 0.3                  # N, stationary std per axis (correlation time: the 1 s default)
