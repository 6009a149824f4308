# IntegralGains tuned by train/tune_integral.py on training seeds only (see its
# docstring); loaded by train.tune_integral.load_gains. Regenerate, do not edit.
integral:
  kip: 1.0
  kiR: 14.0
  force_limit: 1.0
  torque_limit: 0.6
sweep:
  command: nice -n 10 python train/tune_integral.py
  cells:
  - paper_robust
  - n6
  - wind
  seeds: 1000000 .. 1000019
  objective: mean over cells of (whole-episode RMS + last-half RMS) / 2 of |e_p|,
    m
  candidates: 46
  wall_s: 571.3
  default:
    paper_robust_rms: 0.028502
    paper_robust_ss_rms: 0.004205
    n6_rms: 0.039447
    n6_ss_rms: 0.017241
    wind_rms: 0.199132
    wind_ss_rms: 0.211242
    objective: 0.083295
  tuned:
    paper_robust_rms: 0.025332
    paper_robust_ss_rms: 0.004042
    n6_rms: 0.035113
    n6_ss_rms: 0.016207
    wind_rms: 0.185331
    wind_ss_rms: 0.195669
    objective: 0.076949
