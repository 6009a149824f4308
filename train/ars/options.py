"""The options of ``train/ars_residual.py`` (described there) and their checks.

Imports only the standard library, so that ``--help`` and bad options answer before the
numerical core is loaded; ``train.ars.run`` reads them too (a resume checks a run's own).
"""


from __future__ import annotations

import math
from dataclasses import dataclass, field

from train.common import (
    SEED_BLOCK,
    check_integers,
    dataclass_parser,
    explicit_flags,
    option_error,
    parse_overrides,
)

FEATURES = ("own", "gated", "equilibrium")
"""The kinds of ``baselines.features.FEATURE_KINDS`` of width ``FEATURE_DIM`` (54; tests check
they agree), here without its imports: the linear residual's weights are (4, 54)."""


@dataclass
class Args:
    """Command-line arguments (``--iterations`` etc.)."""

    mixture: str = "ars_mix"  # training distribution: a name in data/configs/train/ or a path
    iterations: int = 50  # ARS updates
    directions: int = 12  # perturbation directions per iteration (each flown + and -)
    top: int = 6  # best directions kept per update (ARS's b)
    noise: float = 0.1  # std of the perturbation of each entry of W
    step_size: float = 0.05  # ARS step (scaled by the std of the kept returns)
    scenarios: int = 3  # mixture entries drawn per iteration
    episodes: int = 2  # episodes per scenario and perturbation (same seeds for all)
    validate_every: int = 5  # iterations between validations
    validation_episodes: int = 6  # per validation cell (seeds VALIDATION_SEED + k)
    steps: int | None = None  # control steps per episode (default each scenario's max_steps)
    seed: int = 0  # run seed (directions, scenario draws, episode seeds)
    run_dir: str | None = None  # output folder (default runs/ars_s<seed>_<time>)
    resume: str | None = None  # a run folder to continue
    overwrite: bool = False  # replace the run files of an existing --run-dir
    team_scaled: bool = True  # residual x 8 / N per robot (the team's sum independent of N)
    margin_clipped: bool = True  # residual clipped to the base thrust's margin both ways
    saturation_gated: bool = False  # residual zeroed where the own allocation falls back, in
    # a team near saturation (baselines.integral.saturation_gate)
    saturation_scheduled: bool = False  # the base's attitude gains raised on that gate
    # (baselines.integral.SATURATION_ATTITUDE_GAIN)
    loss_aversion: float = 2.0  # an episode worse than the base scores (1 + this) x its loss
    init: str | None = None  # start from this residual zip's linear actor (default W = 0)
    features: str = "own"  # feature map (baselines.features.FEATURE_KINDS; "equilibrium":
    # zero where the base's integral action settles, e.g. under a constant wind)
    override: list[str] = field(default_factory=list)  # config overrides key=value, applied to
    # every training scenario and validation cell of the mixture


RESUME_FLAGS = frozenset({"resume", "iterations"})


def check_args(args: Args) -> None:
    """Every option in its range (:class:`UsageError` naming the option)."""
    check_integers(args, {"iterations": 1, "directions": 1, "top": 1, "scenarios": 1,
                          "episodes": 1, "validate_every": 1, "validation_episodes": 1,
                          "seed": 0} | ({} if args.steps is None else {"steps": 1}))
    if args.top > args.directions:
        raise option_error(args, "top", f"1 .. --directions ({args.directions})")
    per_iteration = args.episodes * args.scenarios
    if per_iteration * args.iterations > SEED_BLOCK:  # the run's seeds stay in its block
        raise option_error(args, "iterations", f"1 .. {SEED_BLOCK // per_iteration} (at most "
                           f"{SEED_BLOCK} training episodes per run seed, train.common)")
    for name in ("noise", "step_size"):
        if not (math.isfinite(getattr(args, name)) and getattr(args, name) > 0):
            raise option_error(args, name, "a finite number > 0")
    if not (math.isfinite(args.loss_aversion) and args.loss_aversion >= 0):
        raise option_error(args, "loss_aversion", "a finite number >= 0")
    if args.features not in FEATURES:
        raise option_error(args, "features", " or ".join(FEATURES))
    parse_overrides(args.override)


_PARSER = dict(types={"steps": int, "run_dir": str, "resume": str, "init": str},
               list_help="key=value, repeatable", choices={"features": FEATURES})


def parse_args(argv: list[str] | None = None, description: str | None = None) -> Args:
    """Parse ``argv`` into :class:`Args` (``description``: the command's, for ``--help``)."""
    return Args(**vars(dataclass_parser(Args, description, **_PARSER).parse_args(argv)))


def given_options(argv: list[str] | None) -> frozenset[str]:
    """The options ``argv`` gives explicitly (``{"iterations"}``)."""
    return frozenset(explicit_flags(Args, argv, description=None, **_PARSER))


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
