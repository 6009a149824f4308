# Where a policy tuned on the ring has not been looked at: constant disturbances, saturated
# teams and layouts off the ring (issue 18).  Every cell is paper_robust (sensor noise, 5 cm
# attachment perturbation, 0.1 m initial error) with ONE change, listed in its overrides.
# Seeds: episode k of every cell uses seed 100000 + k (see train/evaluate.py for the seed table).
#
# Constant disturbances (no gusts: gust_std 0, as in paper_robust).  The wind is a constant
# force on the assembly, N, inertial frame, z down (+z pushes the payload down).
#   A constant torque: the true centre of mass sits exactly 2 cm from the object centre in a
#   direction drawn per episode (com_offset_mode "circle"), unknown to the robots: the weight
#   then acts as a torque of m g 0.02 = 0.39 N m about the nominal centre.  "circle", not the
#   default "disc" (uniform in the disc), so that every episode carries the same torque; with
#   "disc" a tenth of the episodes would have less than a third of it.
#
# Saturation: hover_fraction = m g (1 + mass_error) / (4 N f_max) (train/evaluation/suite.py) must stay
# below HOVER_LIMIT = 0.95.  The smallest f_max that validates (bisection on check_flyable):
# N = 5: 1.0316 N, N = 6: 0.8596 N; rounded up to 0.01 N: 1.04 N (hover 94.2 %) and 0.86 N
# (94.96 %).  tests/test_stress_suite.py checks that f_max - 0.01 N no longer validates.
# N = 8 at 90 % of hover capacity: m g = 0.9 * 4 N f_max = 25.92 N, m = 2.645 kg (90.003 %),
# with J scaled with m (the same shape, 0.085 m per principal moment, as generalisation.yaml).
#
# Layouts off the ring, drawn per episode from the episode's generator
# (cotransport_env.sim.layouts.draw_attachments), before the 5 cm perturbation:
#   ring_jitter:  the ring's angles alpha_i + U(-0.3, 0.3) rad each (the ring spacing is
#                 0.785 rad), d_i = 0.5 m;
#   ring_spread:  the ring's angles, d_i ~ U(0.3, 0.8) m each;
#   random_layout: d_i ~ U(0.3, 0.8) m and alpha_i ~ U(-pi, pi), all independent, drawn again
#                 until the assembly can hold a level hover with no rotor above 0.9 f_max
#                 (attachments.random_hover_limit; a linear program over all 32 rotors,
#                 cotransport_env.trajectory.feasibility.min_hover_fraction).  About half of the
#                 independent draws cannot hover at all, whatever the controller: in a first
#                 run without the condition the centralised row crashed in exactly the episodes
#                 whose layout needs more than f_max (10 of 20) and flew all the others.  The
#                 centroid of the points is off the payload centre: 0.04 / 0.10 / 0.15 m
#                 (5 / 50 / 95 %).
# Every robot knows its own drawn point (it is in its own observation, as the perturbed point
# already is; the perturbation itself is known too, as in the authors' code).  No robot knows
# another's.  The drawn layouts break Assumption 1 (centro-symmetric pairs): loading these
# cells warns with the static torque imbalance that the paper's allocation leaves at hover
# (cotransport_env.envs.checks.check_layout).  Robots are points here: the simulator has no
# robot-robot collisions, so two drawn points may sit closer than two airframes could.
name: stress
description: paper_robust with constant wind, a CoM offset, saturated teams and drawn layouts
episodes: 50
steady_fraction: 0.5
settle_threshold: 0.02
cells:
  wind_0.3x:                     # 0.3 N along +x, no gusts
    base: paper_robust
    overrides: {disturbances.wind_force: [0.3, 0.0, 0.0], disturbances.gust_std: 0.0}
  wind_0.58xy:                   # the generalisation suite's mean wind, no gusts
    base: paper_robust
    overrides: {disturbances.wind_force: [0.5, 0.3, 0.0], disturbances.gust_std: 0.0}
  wind_0.41xyz:                  # with a vertical (downward) part
    base: paper_robust
    overrides: {disturbances.wind_force: [0.2, -0.2, 0.3], disturbances.gust_std: 0.0}
  com_2cm:                       # constant torque 0.39 N m, direction drawn per episode
    base: paper_robust
    overrides: {disturbances.com_offset: 0.02, disturbances.com_offset_mode: circle}
  n5_saturated:                  # hover 94.2 %
    base: paper_robust
    overrides: {attachments.num_quadrotors: 5, quadrotor.f_max: 1.04}
  n6_saturated:                  # hover 94.96 %
    base: paper_robust
    overrides: {attachments.num_quadrotors: 6, quadrotor.f_max: 0.86}
  n8_hover90:                    # hover 90.0 %
    base: paper_robust
    overrides: {payload.mass: 2.645, payload.inertia: [0.224825, 0.224825, 0.44965]}
  ring_jitter:
    base: paper_robust
    overrides: {attachments.angle_jitter: 0.3}
  ring_spread:
    base: paper_robust
    overrides: {attachments.radius_spread: [0.3, 0.8]}
  random_layout:                 # the moonshot cell (issue 18 item 3)
    base: paper_robust
    overrides: {attachments.layout: random, attachments.radius_spread: [0.3, 0.8]}
