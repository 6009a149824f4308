# ObserverGains and the integral's torque clamp tuned by train/tune_observer.py on
# training seeds only (see its docstring); loaded by
# train.tune_observer.load_observer_base. Regenerate, do not edit.
observer:
  cutoff_hz: 3.0
  leak: 0.5
  force_limit: 2.0
  torque_limit: 3.75
  yaw_limit: 0.05
  integral_seen: false
integral:
  kip: 1.0
  kiR: 14.0
  force_limit: 1.0
  torque_limit: 2.0
sweep:
  command: nice -n 10 python train/tune_observer.py
  integral: configs/baselines/integral_tuned.yaml (relative to the data folder), its
    torque_limit tuned here
  cells:
  - paper_robust
  - n6
  - wind
  - ring_jitter
  - ring_spread
  - random_layout
  - n5_saturated
  seeds:
    paper_robust: 1000000 .. 1000007
    n6: 1000000 .. 1000007
    wind: 1000000 .. 1000007
    ring_jitter: 1000000 .. 1000023
    ring_spread: 1000000 .. 1000023
    random_layout: 1000000 .. 1000023
    n5_saturated: 1000000 .. 1000007
  objective: geometric mean over cells of (whole-episode RMS + last-half RMS) / 2
    of |e_p|, m
  candidates: 79
  wall_s: 535.3
  tuned:
    paper_robust_rms: 0.022078
    paper_robust_ss_rms: 0.001937
    n6_rms: 0.022052
    n6_ss_rms: 0.003898
    wind_rms: 0.081622
    wind_ss_rms: 0.079684
    ring_jitter_rms: 0.022426
    ring_jitter_ss_rms: 0.003882
    ring_spread_rms: 0.024306
    ring_spread_ss_rms: 0.007478
    random_layout_rms: 0.245659
    random_layout_ss_rms: 0.247042
    n5_saturated_rms: 0.088414
    n5_saturated_ss_rms: 0.09236
    objective: 0.034526
