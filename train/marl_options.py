"""The options of ``train/ippo.py`` and ``train/mappo.py`` (the training loop is
``train/marl_run.py``).

Imports only the standard library, so that ``--help`` and bad options answer before torch and
the numerical core are loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from train.common import (
    UsageError,
    check_integers,
    dataclass_parser,
    explicit_flags,
    option_error,
    parse_overrides,
)

MODES = ("thrust", "residual")
"""What the actor outputs: rotor thrusts from scratch, or a residual on the controller."""


@dataclass
class Args:
    """Command-line arguments of ``train/ippo.py`` and ``train/mappo.py``."""

    config: str = "paper_robust"  # scenario name in cotransport_env/data/configs/ or a YAML path
    mode: str = "thrust"  # thrust (rotor thrusts from scratch) or residual (on the controller)
    total_timesteps: int = 20_000_000  # robot-steps in total: one control step of the batch is
    # num_envs x N robot-steps; rounded up to whole rollouts (printed at the start)
    wall_budget: float | None = None  # s of wall time after which training ends (default none)
    seed: int = 0  # run seed: torch seed and training env seeds (train.common table)
    run_dir: str | None = None  # output folder (default runs/<algo>_<mode>_<config>_s<seed>_<time>)
    resume: str | None = None  # a run folder to continue
    overwrite: bool = False  # replace the run files of an existing --run-dir
    override: list[str] = field(default_factory=list)  # config overrides key=value
    num_envs: int = 16  # environment copies B (x N robots per step)
    n_steps: int = 128  # rollout length per copy
    num_minibatches: int = 4  # minibatches per pass over a rollout
    update_epochs: int = 5  # passes over each rollout
    learning_rate: float = 3e-4  # Adam step size
    gamma: float = 0.99  # discount factor per control step (100 Hz)
    gae_lambda: float = 0.95  # GAE lambda
    clip_coef: float = 0.2  # PPO's ratio clip epsilon
    ent_coef: float = 0.0  # weight of the entropy bonus
    vf_coef: float = 0.5  # weight of the value loss
    max_grad_norm: float = 0.5  # gradient norm clip
    log_std_init: float = -1.0  # initial log std of the Gaussian actions (action units)
    hidden: int = 64  # actor and critic widths (two tanh layers each)
    eval_freq: int = 2_000_000  # robot-steps between validations
    eval_episodes: int = 4  # validation episodes (seeds VALIDATION_SEED + k)
    eval_steps: int | None = None  # control steps per validation episode (default max_steps)
    progress_bar: bool = True  # a tqdm bar of the robot-steps


RESUME_FLAGS = frozenset({"resume", "total_timesteps", "wall_budget", "progress_bar"})
_MIN_INT = {"total_timesteps": 1, "seed": 0, "num_envs": 1, "n_steps": 1, "num_minibatches": 1,
            "update_epochs": 1, "hidden": 1, "eval_freq": 1, "eval_episodes": 1}
_POSITIVE = ("learning_rate", "clip_coef", "max_grad_norm")
_PARSER = dict(types={"run_dir": str, "resume": str, "eval_steps": int, "wall_budget": float},
               list_help="key=value, repeatable", choices={"mode": MODES})


def parse_args(argv: list[str] | None, description: str) -> tuple[Args, set[str]]:
    """:class:`Args` of ``argv`` and the names of the options it gives explicitly."""
    args = Args(**vars(dataclass_parser(Args, description, **_PARSER).parse_args(argv)))
    return args, explicit_flags(Args, argv, description=description, **_PARSER)


def check_args(args: Args, source: str = "") -> None:
    """Every option against its allowed range; :class:`UsageError` naming the flag."""
    def bad(name: str, allowed: str) -> UsageError:
        return option_error(args, name, allowed, source)

    check_integers(args, _MIN_INT | ({} if args.eval_steps is None else {"eval_steps": 1}),
                   source)
    for name in _POSITIVE + ("wall_budget",) * (args.wall_budget is not None):
        if not 0 < getattr(args, name) < math.inf:
            raise bad(name, "a number > 0")
    for name in ("gamma", "gae_lambda"):
        if not 0 <= getattr(args, name) <= 1:
            raise bad(name, "a number in [0, 1]")
    for name in ("ent_coef", "vf_coef"):
        if not 0 <= getattr(args, name) < math.inf:
            raise bad(name, "a number >= 0")
    if not math.isfinite(args.log_std_init):
        raise bad("log_std_init", "a finite number")
    if args.mode not in MODES:
        raise bad("mode", " or ".join(MODES))
    if args.resume and args.overwrite:
        raise UsageError("--overwrite cannot be combined with --resume (which continues a run)")
    parse_overrides(args.override)


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
