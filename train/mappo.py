"""MAPPO: PPO with one shared actor on each robot's own view and a centralised critic.

    python train/mappo.py --config paper_robust --total-timesteps 20000000 --seed 0 \
        --run-dir runs/mappo_thrust [--mode thrust|residual] [--wall-budget 1800]

Centralised training, decentralised execution (Yu et al. 2022, "The surprising effectiveness
of PPO in cooperative multi-agent games"): the actor is the same as IPPO's, one network shared
by every robot and fed that robot's own observation only; the critic sees the team's state,
``V(s)`` with ``s`` = ``env.state()`` plus the true tracking errors, reference acceleration and
episode clock (``train.marl.common.central_state``), one value per environment copy given to
all its robots (the team reward is shared).  The critic is used only to train: the deployed
policy never sees ``s``.  ``--mode thrust`` learns the rotor thrusts from scratch,
``--mode residual`` a bounded correction on top of the distributed controller.

Options, run folder, seeds, checkpoints, ``--resume``, ``--overwrite`` and signals: see
``train/marl/run.py``; the saved policy (``best.pt``) flies in the evaluation suite with
``python train/evaluate.py --suite paper --extra-model mappo=RUN_DIR/best.pt``.
"""

from __future__ import annotations

from pathlib import Path

from train.common import cli
from train.marl.options import parse_args


def main(argv: list[str] | None = None) -> Path:
    """Train (or resume) MAPPO; returns the run folder.  The options are parsed and
    checked before torch and the numerical core are imported."""
    args, given = parse_args(argv, __doc__.split("\n")[0])
    from train.marl.run import train

    return train(args, given, "mappo")


def console() -> None:
    """The command: ``python train/mappo.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()
