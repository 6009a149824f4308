"""Training and evaluation entry points (``ppo_residual``, ``evaluate``) and their shared parts."""
