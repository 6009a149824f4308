"""The options of ``train/ppo_residual.py`` (described there) and their checks.

Imports only the standard library, so that ``--help`` and bad options answer before the
numerical core is loaded; ``train.ppo.run`` reads them too (a resume checks a run's own).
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

MAX_FRAMES, MAX_STRIDE = 64, 100
"""``baselines.history``'s bounds, here without its imports (tests check they agree)."""
NONE = "none"
"""``--mixture none`` and ``--init none``: no mixture (``--config`` alone), a zero start."""


@dataclass
class Args:
    """Command-line arguments (``--total-timesteps`` etc.)."""

    config: str = "paper_robust"  # scenario name in cotransport_env/data/configs/ or a YAML path
    total_timesteps: int = 4_000_000  # robot-steps in total: one control step of the batch is
    # num_envs x N robot-steps; rounded up to whole rollouts (printed at the start)
    seed: int = 0  # run seed: torch/PPO seed and training env seeds (train.common table)
    run_dir: str | None = None  # output folder (default runs/<config>_s<seed>_<time>)
    resume: str | None = None  # a run folder to continue
    num_envs: int = 16  # environment copies (x N robots = SB3 sub-envs) of --config; with a
    # --mixture its copies instead (then unused)
    override: list[str] = field(default_factory=list)  # config overrides key=value
    n_steps: int = 512  # rollout length per sub-env (5.12 s)
    batch_size: int = 30592  # minibatch size of the PPO updates (robot-steps): a quarter of
    # a rollout of the default mixture (512 x 239 robots)
    n_epochs: int = 5  # passes over each rollout
    learning_rate: float = 3e-4  # Adam step size
    gamma: float = 0.999  # discount per control step (100 Hz): 10 s, the integral base's slow mode
    gae_lambda: float = 0.99  # GAE lambda
    log_std_init: float = -2.5  # initial log exploration std (of the gSDE weights with use_sde)
    hidden: int = 64  # actor and critic widths (with --init: free actor units, see ppo_recipe)
    actor_layers: int = 1  # hidden layers of the actor (0: linear; bias-free either way)
    use_sde: bool = True  # gSDE: exploration noise held for sde_sample_freq steps per robot
    sde_sample_freq: int = 50  # control steps (0.5 s) between noise draws; -1: once per rollout
    team_noise: bool = True  # one gSDE noise draw per team, shared by its robots
    # (train.ppo.model.share_team_noise)
    eval_freq: int = 250_000  # robot-steps between validations
    eval_episodes: int = 4  # validation episodes per cell (seeds VALIDATION_SEED + k): they
    # choose the leader
    confirm_episodes: int = 64  # confirmation episodes in all, spread evenly over the cells
    # (rounded up; seeds CONFIRM_SEED + k, train.ppo.callbacks): a candidate replaces the start
    # only if it beats it on them beyond the noise
    eval_steps: int | None = None  # control steps per validation episode (default max_steps)
    progress_bar: bool = True  # a tqdm bar of the robot-steps
    overwrite: bool = False  # replace the run files of an existing --run-dir
    base: str = "observer"  # base of the residual (BASES): controller, integral_tuned,
    # integral_stress (the ARS residual's: integral_tuned with kip_z = STRESS_KIP_Z and its
    # attitude gains scheduled near saturation) or observer (the tuned wrench observer on
    # integral_tuned: train/evaluate.py's observer row)
    mixture: str = "ppo_observer_mix"  # training scenarios in data/configs/train/ or a path;
    # none: --config alone
    features: str = "equilibrium"  # residual features (baselines.features.FEATURE_KINDS;
    # wrench: also the base's own command, estimate, integral terms and thrusts)
    init: str = NONE  # linear residual to start from (+ ReLU part), e.g. the shipped
    # cotransport_env/data/models/residual_stress.npz with --base integral_stress; none: 0
    train_linear: bool = True  # PPO also trains the --init linear part (else only the ReLU
    # correction on top of it)
    team_scaled: bool = True  # residual x 8 / N per robot (as the ARS residual)
    margin_clipped: bool = True  # residual clipped to the base thrust's margin both ways
    saturation_gated: bool = False  # residual zeroed where the robot's own allocation falls
    # back, in a team near saturation (baselines.integral.saturation_gate); off since the
    # teacher: its labels there are the allocation's correction (models/README.md, session 13)
    saturation_scheduled: bool = False  # the base's attitude gains raised near saturation on
    # that gate (baselines.integral.SATURATION_ATTITUDE_GAIN); always on with integral_stress
    reward: str = "log"  # log: -log(1 + (|e_p| / 2 mm)^2) per step (ppo_recipe); env: the env's
    critic_warmup: int = 200_000  # robot-steps at the start with the actor frozen
    privileged_critic: bool = False  # the critic also reads the team's true state, disturbance
    # and layout (train.ppo.privileged); the actor reads the robot's own features only; so far
    # measured worse than without (models/README.md)
    history: int = 1  # the actor reads the robot's last K feature vectors, newest first
    # (baselines.history, train.ppo.history); 1: today's actor, the features alone
    history_stride: int = 1  # control steps between the --history vectors
    residual_scale: float | None = 0.3  # N per rotor at |a| = 1, recorded in the model (which
    # then flies it in any scenario); three times the scenario's env.residual_scale (0.1) since
    # session 13: the teacher's student gains more in random layouts and the saturated teams
    # (models/README.md); None: the scenario's
    teacher: str = "allocation"  # before PPO, DAgger of the actor onto a privileged teacher
    # (train.ppo.teacher: the team's wrench realised with the true layout); none: no teacher
    # (needed with --base controller and --privileged-critic)
    teacher_iterations: int = 4  # DAgger rounds: roll the student out, label, aggregate, refit
    teacher_steps: int = 2500  # control steps of the training mixture per round (its robot-steps
    # count in --total-timesteps)
    teacher_keep: float = 0.05  # fraction of each round's labelled robot-steps kept for the fit
    teacher_epochs: int = 10  # passes of the fit over the aggregated labels per round
    teacher_batch: int = 4096  # minibatch of the fit (robot-steps)
    teacher_lr: float = 1e-3  # Adam step size of the fit


BASES = ("controller", "integral_tuned", "integral_stress", "observer")
"""The base controllers ``--base`` accepts."""
STRESS_KIP_Z = 8.0
"""N/(m s): the vertical position integral gain of the ``integral_stress`` base (the shipped
``cotransport_env/data/models/residual_stress.npz``'s,
``baselines.integral.IntegralGains.kip_z``)."""
FEATURES = ("own", "gated", "equilibrium", "wrench")
"""``baselines.features.FEATURE_KINDS`` (tests check they agree), here without its imports."""
WIDE_FEATURES = ("wrench",)
"""The kinds wider than the 54 error features (``baselines.features.feature_dim``): no
``--init`` linear part or privileged critic is built for them."""
TEACHERS = (NONE, "allocation")
"""The teachers ``--teacher`` accepts (``train.ppo.teacher``)."""
REWARDS = ("log", "env")
"""The rewards ``--reward`` accepts (``train.ppo.recipe``)."""
LEGACY = {"saturation_gated": False, "train_linear": True, "team_noise": False,
          "privileged_critic": False, "saturation_scheduled": False, "history": 1,
          "history_stride": 1, "teacher": NONE, "residual_scale": None}
"""What a run whose ``args.json`` predates an option ran with (no saturation gate, every
weight trained)."""
RESUME_FLAGS = frozenset({"resume", "total_timesteps", "progress_bar"})
"""The options ``--resume`` takes; any other must be left out or equal the run's own."""
_MIN_INT = {"total_timesteps": 1, "seed": 0, "num_envs": 1, "n_steps": 1, "batch_size": 1,
            "n_epochs": 1, "hidden": 1, "actor_layers": 0, "sde_sample_freq": -1,
            "eval_freq": 1, "eval_episodes": 1, "confirm_episodes": 2, "critic_warmup": 0,
            "history": 1, "history_stride": 1, "teacher_iterations": 1, "teacher_steps": 1,
            "teacher_epochs": 1, "teacher_batch": 1}
"""Smallest value of each integer option (``seed >= 0`` keeps the training seeds above the
validation seeds, see ``train.common``; ``sde_sample_freq = -1`` means once per rollout)."""
_PARSER = dict(types={"run_dir": str, "resume": str, "eval_steps": int, "mixture": str,
                      "residual_scale": float},
               list_help="key=value, repeatable",
               choices={"base": BASES, "features": FEATURES, "reward": REWARDS,
                        "teacher": TEACHERS})


def parse_args(argv: list[str] | None = None, description: str | None = None) -> Args:
    """Parse ``argv`` into :class:`Args` (``description``: the command's, for ``--help``)."""
    return Args(**vars(dataclass_parser(Args, description, **_PARSER).parse_args(argv)))


def given_options(argv: list[str] | None = None) -> set[str]:
    """The fields of :class:`Args` whose options ``argv`` gives explicitly."""
    return explicit_flags(Args, argv, description=None, **_PARSER)


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_args(args: Args, source: str = "") -> None:
    """Every option against its allowed range (``source``: where they came from, if not the
    command line); raises :class:`UsageError` before anything is written."""
    def bad(name: str, allowed: str) -> UsageError:
        return option_error(args, name, allowed, source)

    check_integers(args, _MIN_INT | ({} if args.eval_steps is None else {"eval_steps": 1}),
                   source)
    for name, ok, allowed in (("learning_rate", lambda v: 0 < v < math.inf, "a number > 0"),
                              ("gamma", lambda v: 0 < v <= 1, "a number in (0, 1]"),
                              ("gae_lambda", lambda v: 0 <= v <= 1, "a number in [0, 1]"),
                              ("log_std_init", math.isfinite, "a finite number"),
                              ("teacher_keep", lambda v: 0 < v <= 1, "a number in (0, 1]"),
                              ("teacher_lr", lambda v: 0 < v < math.inf, "a number > 0")):
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not ok(v):
            raise bad(name, allowed)
    if args.base not in BASES:
        raise bad("base", " or ".join(BASES))
    if args.features not in FEATURES:
        raise bad("features", " or ".join(FEATURES))
    if args.features in WIDE_FEATURES and args.base == "controller":
        raise bad("features", "own, gated or equilibrium with --base controller (wrench reads "
                  "the base's command and integrators)")
    if args.features in WIDE_FEATURES and (optional(args.init) is not None
                                           or args.privileged_critic):
        raise bad("features", f"own, gated or equilibrium with --init or --privileged-critic "
                  f"(both are built on the 54 error features; or --init {NONE} and no "
                  f"--privileged-critic)")
    if args.reward not in REWARDS:
        raise bad("reward", " or ".join(REWARDS))
    if args.teacher not in TEACHERS:
        raise bad("teacher", " or ".join(TEACHERS))
    if args.teacher != NONE and args.base == "controller":
        raise bad("teacher", f"{NONE} with --base controller (the teacher reads the base's "
                  f"wrench, which the plain controller keeps inside its compiled kernel)")
    if args.teacher != NONE and args.privileged_critic:
        raise bad("teacher", f"{NONE} with --privileged-critic (the student is fitted on the "
                  f"robot's own inputs alone)")
    if args.team_noise and not args.use_sde:
        raise bad("team_noise", "False without --use-sde (the shared draw is gSDE's)")
    if optional(args.init) is None and not args.train_linear:
        raise bad("train_linear", f"True without --init (there is no linear part: --init "
                  f"{NONE})")
    if optional(args.init) is not None and args.actor_layers < 1:
        raise bad("actor_layers", f"an integer >= 1 with --init (or --init {NONE})")
    if args.saturation_scheduled and args.base == "controller":
        raise bad("saturation_scheduled", "False with --base controller (the schedule is the "
                  "integral base's)")
    if args.privileged_critic and args.actor_layers < 1:
        raise bad("privileged_critic", "False with --actor-layers 0 (a linear actor's gSDE noise "
                  "would read the privileged inputs)")
    if args.privileged_critic and args.history > 1:
        raise bad("privileged_critic", "False with --history above 1 (the privileged inputs "
                  "follow the 54 features)")
    for name, top in (("history", MAX_FRAMES), ("history_stride", MAX_STRIDE)):
        if getattr(args, name) > top:
            raise bad(name, f"an integer in [1, {top}]")
    if args.resume and args.overwrite:
        raise UsageError("--overwrite cannot be combined with --resume (which continues a run)")
    overrides = parse_overrides(args.override)
    if args.residual_scale is not None:
        v = args.residual_scale
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < math.inf:
            raise bad("residual_scale", "a finite number >= 0 (N per rotor), or leave it out "
                      "for the scenario's")
        if {"env.residual_scale", "residual_scale"} & set(overrides):
            raise UsageError("--residual-scale and --override env.residual_scale both set the "
                             "residual's scale: give it once, as --residual-scale X (its "
                             "default is 0.3, which the model records)")


def optional(value: str | None) -> str | None:
    """None for ``none`` (or None): ``--mixture none``, ``--init none``."""
    return None if value is None or value.lower() == NONE else value


def history_options(args: Args) -> dict:
    """The ``ResidualPolicy`` history options of a run (none for ``--history 1``)."""
    return {} if args.history == 1 else {"history": args.history,
                                         "history_stride": args.history_stride}


def switches(args: Args) -> dict:
    """The ``ResidualPolicy`` switches of a run (``baselines.residual.SWITCHES``)."""
    return {"team_scaled": args.team_scaled, "margin_clipped": args.margin_clipped,
            "saturation_gated": args.saturation_gated,
            "saturation_scheduled": args.saturation_scheduled or args.base == "integral_stress"}


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
