"""What ``train/rllib_ppo.py`` runs on Ray RLlib: ``options`` (standard library only) and
``run``."""
