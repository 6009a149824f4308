"""IPPO: independent PPO for the robots, one shared actor, a critic on each robot's own view.

    python train/ippo.py --config paper_robust --total-timesteps 20000000 --seed 0 \
        --run-dir runs/ippo_thrust [--mode thrust|residual] [--wall-budget 1800]

Decentralised training and execution (de Witt et al. 2020, "Is independent learning all you
need in the StarCraft multi-agent challenge?"): every robot is an agent with the same actor
(parameter sharing) and the same critic network, each evaluated on that robot's own observation
only, ``V(o_i)``; the advantage of robot i comes from its own value estimates and the shared
team reward.  ``--mode thrust`` learns the four rotor thrusts from scratch (``env.action_mode``
thrust, a in [-1, 1] -> f in [0, f_max]); ``--mode residual`` learns a correction of
``env.residual_scale`` N per rotor at most on top of the distributed controller.

Options, run folder, seeds, checkpoints, ``--resume``, ``--overwrite`` and signals: see
``train/marl/run.py``; the saved policy (``best.pt``) flies in the evaluation suite with
``python train/evaluate.py --suite paper --extra-model ippo=RUN_DIR/best.pt``.
"""

from __future__ import annotations

from pathlib import Path

from train.common import cli
from train.marl.options import parse_args


def main(argv: list[str] | None = None) -> Path:
    """Train (or resume) IPPO; returns the run folder.  The options are parsed and
    checked before torch and the numerical core are imported."""
    args, given = parse_args(argv, __doc__.split("\n")[0])
    from train.marl.run import train

    return train(args, given, "ippo")


def console() -> None:
    """The command: ``python train/ippo.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()
