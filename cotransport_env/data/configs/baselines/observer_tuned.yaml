# ObserverGains tuned by train/tune_observer.py on training seeds only (see its
# docstring); loaded by train.tune_observer.load_observer. Regenerate, do not edit.
observer:
  cutoff_hz: 2.0
  leak: 1.0
  force_limit: 2.0
  torque_limit: 1.0
  yaw_limit: 0.05
  integral_seen: false
sweep:
  command: nice -n 10 python train/tune_observer.py
  integral: configs/baselines/integral_tuned.yaml
  cells:
  - paper_robust
  - n6
  - wind
  - ring_jitter
  seeds: 1000000 .. 1000007
  objective: mean over cells of (whole-episode RMS + last-half RMS) / 2 of |e_p|,
    m
  candidates: 22
  wall_s: 489.6
  tuned:
    paper_robust_rms: 0.022147
    paper_robust_ss_rms: 0.002829
    n6_rms: 0.022592
    n6_ss_rms: 0.005176
    wind_rms: 0.084296
    wind_ss_rms: 0.081952
    ring_jitter_rms: 0.023522
    ring_jitter_ss_rms: 0.00439
    objective: 0.030863
