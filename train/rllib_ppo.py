"""Multi-agent PPO on Ray RLlib: one policy shared by every robot, locally or on a Ray cluster.

    pip install -c constraints-rllib.txt -e ".[rllib]"    # RLlib pins gymnasium 1.2.2
    python train/rllib_ppo.py --config paper_robust --total-timesteps 200000 --seed 0
    ray start --head                                      # on the head node, then on each worker:
    ray start --address HEAD_IP:6379                      # ... and from any node of the cluster:
    python train/rllib_ppo.py --address auto --num-env-runners 8 --total-timesteps 5000000

The env is ``cotransport_env.parallel_env`` wrapped by RLlib's ``ParallelPettingZooEnv``; the
policy ``shared`` is mapped to every agent (the robots have the same spaces, and each acts on
its own observation only, so it stays decentralised).  ``--action-mode residual`` (default)
learns a residual on top of the distributed controller (the env adds it; ``env.residual_scale``
N per rotor at |a| = 1), ``thrust`` learns the rotor thrusts from scratch.

Run folder (``--run-dir``, default ``runs/rllib_<config>_s<seed>_<YYYYmmdd-HHMMSS>``):
``args.json``, ``progress.csv`` (one row per iteration: env steps, mean episode return, wall
clock), ``checkpoint/`` (``Algorithm.save_to_path``, replaced after every ``--checkpoint-every``
iterations and at the end), ``tb/`` (TensorBoard: the scalars of ``train.runs.scalars``, from
``--eval-episodes`` validation episodes at each checkpoint) and ``state.json`` (written last:
iterations, env steps, wall time, the Ray nodes the env runners sampled on).
``--resume RUN_DIR`` restores the algorithm from its checkpoint and trains on until
``--total-timesteps``; the other options come from its ``args.json``, and only
``--address``, ``--num-env-runners`` and ``--num-envs-per-env-runner`` may differ from it (a
run can move to a cluster), any other option given must agree.

The trained policy runs behind the project's ``Policy`` protocol: :class:`RLlibPolicy`
(``RLlibPolicy.load(RUN_DIR)``) gives thrust-mode actions for ``{agent: obs}`` or rows, so the
evaluation suite flies it like any other policy (``train/evaluate.py --rllib NAME=RUN_DIR``).
Ray, torch and RLlib are imported only when used; the rest of the project never needs them.
"""

from __future__ import annotations

from pathlib import Path

from train.common import cli
from train.rllib.options import given_options, parse_args, require_rllib


def main(argv: list[str] | None = None) -> Path:
    """Train until ``--total-timesteps`` env steps; returns the run folder
    (``train.rllib.run.train``).  The options are parsed and checked, and Ray looked for,
    before the numerical core is imported."""
    args, given = parse_args(argv, __doc__.split("\n")[0]), given_options(argv)
    require_rllib("train/rllib_ppo.py")
    from train.rllib.run import train

    return train(args, given)


def console() -> None:
    """The command: ``python train/rllib_ppo.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()
