"""Training and evaluation: the commands, and the library modules they share.

Commands (each parses its options before it imports the numerical core, so ``--help`` answers
at once; ``python train/<name>.py`` or the console script of ``pyproject.toml``):

| command                | console script              | what it does                          |
|------------------------|-----------------------------|---------------------------------------|
| ``evaluate.py``        | ``cotransport-evaluate``    | policies on the suites, with intervals |
| ``ars_residual.py``    | ``cotransport-train-ars``   | the shipped ARS residual              |
| ``ppo_residual.py``    | ``cotransport-train-ppo``   | PPO residual (SB3)                    |
| ``ippo.py``            | ``cotransport-train-ippo``  | IPPO                                  |
| ``mappo.py``           | ``cotransport-train-mappo`` | MAPPO                                 |
| ``rllib_ppo.py``       | ``cotransport-train-rllib`` | multi-agent PPO on Ray RLlib          |
| ``sweep.py``           | ``cotransport-sweep``       | a Ray Tune grid of ``ppo_residual``   |
| ``tune_integral.py``   | ``cotransport-tune-integral`` | the integral baseline's gains     |
| ``tune_observer.py``   |                             | the wrench observer's gains           |
| ``view.py``            | ``cotransport-view``        | a 3D replay in the browser (viser)    |
| ``outside.py``         |                             | scenarios outside the suites          |
| ``readme_table.py``    |                             | README and docs/results.md tables     |
| ``reproduce.py``       | ``cotransport-reproduce``   | the paper's figures, with the peers   |

Every trainer takes ``--override key=value`` (config entries, as ``evaluate.py`` does) and
writes the same TensorBoard scalars under ``<run-dir>/tb`` (``scalars``).

The work behind the commands lives in packages by domain (running one of their modules says
so and exits 1); each command parses its options (standard library only) before importing the
rest:

- ``train.ppo``: ``options``, ``run``, ``model``, ``recipe``, ``callbacks``, ``privileged``;
- ``train.ars`` and ``train.rllib``: ``options``, ``run``;
- ``train.marl``: ``options``, ``common`` (networks, GAE, the PPO update), ``run``;
- ``train.evaluation``: ``options``, ``run``, ``suite``, ``scoring``, ``flights``, ``report``,
  ``outside_options``, ``outside_run``;
- ``train.runs``: ``folder`` (run folders), ``scalars``, ``scenario_mix``, ``state_checks``.

``common`` (option parsing, seeds) is shared by every command.
"""
