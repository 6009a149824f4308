"""What ``train/ippo.py`` and ``train/mappo.py`` run: ``options`` (standard library only),
``common`` (the actor, the two critics and their checks) and ``run`` (the training loop)."""
