# ObserverGains tuned by train/tune_observer.py on training seeds only (see its
# docstring); loaded by train.tune_observer.load_observer. Regenerate, do not edit.
observer:
  cutoff_hz: 2.0
  leak: 4.0
  force_limit: 2.0
  torque_limit: 3.0
  yaw_limit: 0.05
  integral_seen: true
integral:
  kip: 1.0
  kiR: 14.0
  force_limit: 1.0
  torque_limit: 0.6
  kip_z: null
sweep:
  command: nice -n 10 python train/tune_observer.py --torque-limits 0.5 1 2 3 --integral-torque-limits
    0.6 2 --cells ring_spread random_layout n5_saturated
  integral: configs/baselines/integral_tuned.yaml, its torque_limit from --integral-torque-limits
  cells:
  - paper_robust
  - n6
  - wind
  - ring_jitter
  - ring_spread
  - random_layout
  - n5_saturated
  seeds: 1000000 .. 1000007
  objective: mean over cells of (whole-episode RMS + last-half RMS) / 2 of |e_p|,
    m
  candidates: 76
  wall_s: 579.3
  tuned:
    paper_robust_rms: 0.023323
    paper_robust_ss_rms: 0.002866
    n6_rms: 0.025123
    n6_ss_rms: 0.00897
    wind_rms: 0.094417
    wind_ss_rms: 0.094853
    ring_jitter_rms: 0.024429
    ring_jitter_ss_rms: 0.003579
    ring_spread_rms: 0.027842
    ring_spread_ss_rms: 0.00607
    random_layout_rms: 0.299331
    random_layout_ss_rms: 0.297669
    n5_saturated_rms: 0.075272
    n5_saturated_ss_rms: 0.073156
    objective: 0.075493
