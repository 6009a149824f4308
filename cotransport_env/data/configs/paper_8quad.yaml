# The paper's nominal scenario (Wang et al., ICRA 2018, Sec. VI): 8 quadrotors on a 2 kg
# assembly, centro-symmetric ring, perfect sensing, no disturbances.
#
# Every field not listed here has the default of its config dataclass (cotransport_env/config/__init__.py),
# which documents its unit and source; this file states only what differs from those defaults
# (tests/test_config_defaults.py checks that it does), so that each value has one home.
# Sources of defaults beyond the dataclass comments:
#   payload.inertia: Sec. VI (the authors' code uses m/12, m/12, m/6).
#   quadrotor.moment_arm: the authors' 0.2 m rotor arm on the diagonal (0.2 / sqrt 2).
#   quadrotor.f_max: Sec. VI (>= 6 quadrotors are needed to hover).
#   sim.control_dt, sim.physics_substeps: not given by the paper, our choice (halving the
#     substeps changes the errors by < 1e-6 m).
reference:
  height: 0.2                    # m, vertical oscillation amplitude: makes the figure-eight 3D
                                 # (the paper's FMT* course is not published)
