"""The options of ``train/outside.py`` (standard library only, so that ``--help`` answers at once
and ``train.evaluation.outside_run`` can name them without importing the command)."""

from __future__ import annotations

from dataclasses import dataclass, field

from train.evaluation.options import DEFAULT_MODEL

OUTSIDE_SEED = 5_000_000


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = 30  # per scenario and policy
    seed: int = OUTSIDE_SEED  # first episode seed (every scenario flies the same seeds)
    only: list[str] = field(default_factory=list)  # scenario names (default all)
    model: str = str(DEFAULT_MODEL)  # the learned residual (.npz policy file or SB3 zip)
    steps: int | None = None  # control steps per episode (default each scenario's max_steps)
    smoke: bool = False  # a check that it runs: 2 episodes of the first scenario, 50 steps
    out: str = "outputs/outside"  # folder for table.md, table.txt and results.json
    progress_bar: bool = True  # a tqdm bar per cell


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
