"""What ``train/ars_residual.py`` runs: ``options`` (standard library only) and ``run``."""
