# The paper's scenarios (cotransport_env/data/configs/*.yaml) as an evaluation suite: python train/evaluate.py --suite paper
# Seeds: episode k of every cell uses seed 100000 + k (see train/evaluate.py for the seed table).
name: paper
description: the paper's nominal, robustness and hard scenarios
episodes: 50                     # per cell and policy
steady_fraction: 0.5             # steady-state RMS over the last half of each episode
settle_threshold: 0.02           # m, settling band of |e_p|
cells:
  paper_8quad: {base: paper_8quad}
  paper_robust: {base: paper_robust}
  hard: {base: hard}
