"""The options of ``train/evaluate.py`` (described there) and the policy names.

Imports only the standard library, so that ``--help`` answers before the numerical core is
loaded; ``train.evaluation.run`` reads them too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from cotransport_env.package_data import MODEL_DIR
from train.common import SUITE_SEED, dataclass_parser

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = MODEL_DIR / "residual_teacher.npz"
"""The shipped learned policy (``cotransport_env/data/models/README.md``): what ``--model`` and the
``residual`` row fly.  The default ``python train/ppo_residual.py``'s product since session 15
(the SB3 student on the wrench observer); the ARS residual before it is ``residual_stress.npz``."""
BASELINES = ("controller", "integral", "integral_tuned", "observer")
REFERENCES = ("centralised", "centralised_pd", "centralised_observer")  # the upper rows
# (train/evaluate.py's docstring)
POLICIES = BASELINES + ("residual",) + REFERENCES
DEFAULT_SUITES = ("paper", "generalisation", "stress")  # the default run: every suite


@dataclass
class Args:
    """Command-line arguments."""

    suite: list[str] = field(default_factory=list)  # names in data/configs/suites/ or paths
    # (default: paper, generalisation and stress)
    scenario: list[str] = field(default_factory=list)  # scenarios as one ad-hoc suite instead
    policy: list[str] = field(default_factory=list)  # policies to fly: controller, integral,
    # integral_tuned, observer, residual, centralised, centralised_pd, centralised_observer,
    # or an --extra-model or --rllib NAME (default: all eight)
    method: list[str] = field(default_factory=list)  # alias of --policy
    model: str = str(DEFAULT_MODEL)  # residual policy file (.npz, or an SB3 PPO .zip)
    extra_model: list[str] = field(default_factory=list)  # NAME=PATH: residual .zip, IPPO/MAPPO .pt
    rllib: list[str] = field(default_factory=list)  # train/rllib_ppo.py runs, NAME=RUN_DIR
    # (needs the rllib extra)
    override: list[str] = field(default_factory=list)  # config overrides key=value, applied to
    # every cell of every suite
    episodes: int | None = None  # per cell and policy (default the suite's: 50)
    seed: int = SUITE_SEED  # first episode seed, any integer >= 0
    steps: int | None = None  # control steps per episode (default each cell's max_steps)
    out: str = "outputs/eval"  # folder for the table, CSV, JSON, plots and GIF
    json: str | None = None  # results JSON (default <out>/results.json)
    overwrite: bool = False  # replace the results of an earlier evaluation in --out (--json)
    plots: bool = True  # errors_<cell>.png per cell
    gif: bool = False  # hard_episode.gif: one hard episode per policy, side by side
    progress_bar: bool = True  # a tqdm bar per cell
    jobs: int = 0  # worker processes flying the runs; 0: auto (one per CPU, at most 4, when
    # the evaluation is large enough to pay for starting them: train/evaluation/flights.py)


def parse_args(argv: list[str] | None = None, description: str | None = None) -> Args:
    """Parse ``argv`` into :class:`Args` (names are checked by ``train.evaluation.run.prepare``;
    ``description``: the command's, for ``--help``)."""
    p = dataclass_parser(Args, description, {"json": str, "steps": int, "episodes": int})
    return Args(**vars(p.parse_args(argv)))


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
