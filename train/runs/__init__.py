"""What every trainer shares: ``folder`` (the run folder: atomic checkpoints, locks, resume,
``--overwrite``), ``scalars`` (TensorBoard), ``scenario_mix`` (training across a scenario
distribution) and ``state_checks`` (checks of saved optimiser states)."""
