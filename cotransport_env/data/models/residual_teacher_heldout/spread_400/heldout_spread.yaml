name: heldout_spread
description: issue 29 item 3's ring_spread cell alone, for a second, independent held-out block (seeds 3 100 200 + k)
episodes: 20
steady_fraction: 0.5
settle_threshold: 0.02
cells:
  ring_spread:
    base: paper_robust
    overrides: {attachments.radius_spread: [0.3, 0.8]}
