# The paper's nominal scenario (Wang et al., ICRA 2018, Sec. VI): 8 quadrotors on a 2 kg
# assembly, centro-symmetric ring, perfect sensing, no disturbances.
#
# Every field not listed here has the default of its dataclass in cotransport_env/config.py,
# where each default is documented with its unit and source (Sec. VI or the authors' code):
# m = 2 kg, J = diag(0.17, 0.17, 0.34) kg m^2, g = 9.8 m/s^2, the "x" layout with r = 0.1414 m,
# c = 0.02 m, f_max = 0.9 N, 8 robots on a 0.5 m ring, the authors' gains, 100 Hz control with
# 5 RK4 substeps, 20 s episodes, no noise, no disturbances.  This file states only what differs
# from those defaults (tests/test_config_defaults.py checks that it does), so each value has
# one home.
reference:
  height: 0.2                    # m, vertical oscillation amplitude: makes the figure-eight 3D
                                 # (the paper's FMT* course is not published)
