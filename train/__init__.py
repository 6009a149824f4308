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

Library modules (running one says so and exits 1): ``common`` (option parsing, seeds), ``suite``
(the suite files), ``scoring`` (flying and scoring them), ``flights`` (its worker processes),
``ppo_model`` (what ``ppo_residual`` trains), ``ppo_callbacks`` (its validation, the choice
of its result and stops), ``ppo_privileged`` (its asymmetric critic), ``report``,
``scalars``, ``run_folder``, ``scenario_mix``, ``state_checks``, ``marl_common``;
each command's options (standard library only: ``eval_options``, ``ppo_options``,
``ars_options``, ``marl_options``, ``rllib_options``, ``outside_options``) and the work behind
it, imported once the options are checked
(``eval_run``, ``ppo_run``, ``ars_run``, ``marl_run``, ``rllib_run``, ``outside_run``).
"""
