"""What ``train/ppo_residual.py`` runs: ``options`` (standard library only, so ``--help``
answers at once), ``run`` (the training loop), ``model`` (the policy and its env), ``recipe``
(the default recipe and the paired gain), ``callbacks`` (validation and the choice of the
result) and ``privileged`` (the asymmetric critic)."""
