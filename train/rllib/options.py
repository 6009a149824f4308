"""The options of ``train/rllib_ppo.py`` (described there), their checks and where RLlib
lives.

Imports only the standard library, so that ``--help`` and bad options answer before the
numerical core (and Ray) are loaded; ``train.rllib.run`` reads them too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from train.common import UsageError, dataclass_parser, explicit_flags, parse_overrides

ENV_NAME = "cotransport_parallel"
POLICY_ID = "shared"
ACTION_MODES = ("residual", "thrust")
DEFAULT_HIDDEN = (64, 64)
PROGRESS_HEADER = ["iteration", "env_steps", "episode_return_mean", "episode_len_mean", "wall_s"]
RLLIB_SETUP = ('python -m venv .venv-rllib && . .venv-rllib/bin/activate && '
               'pip install -c constraints-rllib.txt -e ".[rllib,train]"')
"""Where Ray RLlib lives (docs/rllib.md, "Training across machines on Ray"): a venv of its own,
as RLlib pins gymnasium 1.2.2."""


def require_rllib(what: str) -> None:
    """A :class:`UsageError` saying which venv and extra ``what`` needs, unless Ray RLlib
    imports."""
    try:
        import ray.rllib  # noqa: F401
    except ImportError as err:
        raise UsageError(f"{what} needs Ray RLlib, which this Python cannot import ({err}); it "
                         f"has a venv of its own: {RLLIB_SETUP} (docs/rllib.md, \"Training "
                         "across machines on Ray\")") from None


@dataclass
class Args:
    """Command-line arguments."""

    config: str = "paper_robust"  # scenario name (cotransport_env/data/configs/) or YAML path
    action_mode: str = "residual"  # residual (on top of the controller) or thrust
    override: list[str] = field(default_factory=list)  # config overrides key=value
    max_cycles: int = 500  # control steps per training episode (PettingZoo's max_cycles)
    total_timesteps: int = 200_000  # env steps to train for (one env step moves all N robots:
    # N agent steps); rounded up to whole iterations of --train-batch-size (printed)
    seed: int = 0  # RLlib's seed (env runners, module initialisation)
    run_dir: str | None = None  # default runs/rllib_<config>_s<seed>_<time>
    address: str | None = None  # Ray cluster to join ("auto", "HEAD_IP:6379"); default local
    num_env_runners: int = 0  # remote sampling workers (0: sample in the driver process)
    num_envs_per_env_runner: int = 1  # env copies stepped by each runner
    train_batch_size: int = 4000  # env steps per iteration
    minibatch_size: int = 1000  # SGD minibatch (agent steps)
    num_epochs: int = 4  # SGD passes per iteration
    lr: float = 3e-4  # Adam learning rate
    hidden: list[int] = field(default_factory=list)  # MLP widths, policy and value (default 64 64)
    checkpoint_every: int = 5  # iterations between checkpoints (and one at the end)
    resume: str | None = None  # run folder to continue
    eval_episodes: int = 4  # validation episodes at each checkpoint (seeds VALIDATION_SEED + k)


RESUME_FLAGS = frozenset({"resume", "total_timesteps", "address", "num_env_runners",
                          "num_envs_per_env_runner"})
"""The options a ``--resume`` may change; any other given must equal the run's own."""
_PARSER = dict(types={"run_dir": str, "address": str, "resume": str},
               list_help="key=value, repeatable", choices={"action_mode": ACTION_MODES})


def parse_args(argv: list[str] | None = None, description: str | None = None) -> Args:
    """Parse ``argv`` into :class:`Args` and check the values (``description``: the
    command's, for ``--help``)."""
    p = dataclass_parser(Args, description, **_PARSER)
    args = Args(**vars(p.parse_args(argv)))
    try:
        args.hidden = [int(h) for h in args.hidden] or list(DEFAULT_HIDDEN)
    except ValueError:
        raise UsageError(f"--hidden {' '.join(args.hidden)}; allowed: integers >= 1") from None
    check_args(args)
    return args


def check_args(args: Args) -> None:
    """Refuse values RLlib would fail on later (or silently misuse), naming the flag."""
    if args.action_mode not in ACTION_MODES:
        raise UsageError(f"--action-mode {args.action_mode!r}; allowed: residual, thrust")
    for name in ("max_cycles", "total_timesteps", "train_batch_size", "minibatch_size",
                 "num_epochs", "num_envs_per_env_runner", "checkpoint_every", "eval_episodes"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} {getattr(args, name)}; "
                             "allowed: an integer >= 1")
    if args.num_env_runners < 0:
        raise UsageError(f"--num-env-runners {args.num_env_runners}; allowed: an integer >= 0")
    if not args.lr > 0:
        raise UsageError(f"--lr {args.lr}; allowed: a float > 0")
    if not args.hidden or min(args.hidden) < 1:
        raise UsageError(f"--hidden {args.hidden}; allowed: one or more integers >= 1")
    parse_overrides(args.override)


def given_options(argv: list[str] | None = None) -> set[str]:
    """The fields of :class:`Args` whose options ``argv`` gives explicitly."""
    return explicit_flags(Args, argv, description=None, **_PARSER)


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
