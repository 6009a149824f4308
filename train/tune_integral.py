"""Tune the integral baseline's gains (``baselines.IntegralGains``) on training seeds only.

    nice -n 10 python train/tune_integral.py

A documented three-stage search; every candidate flies the same episodes:

1. grid over ``kip`` (N/(m s)) x ``kiR`` (N m/s) with the default anti-windup limits;
2. grid over ``force_limit`` (N) x ``torque_limit`` (N m) at the best gains of stage 1;
3. a 3 x 3 refinement of ``kip`` and ``kiR`` (x0.7, x1, x1.4) at the best limits.

Episodes: ``--episodes`` per cell with seeds ``TUNE_SEED + k`` (1 000 000 + k, the training
range of ``train.common``; the evaluation suites use 100 000 + k), in the cells ``paper_robust``
(``cotransport_env/data/configs/paper_robust.yaml``) and ``n6`` and ``wind`` of
``cotransport_env/data/configs/suites/generalisation.yaml``. Objective (lower is better): the mean
over cells of ``(whole-episode RMS + steady-state RMS) / 2``
of ``|e_p|`` (m), each a mean over the cell's episodes; steady state is the last half.  The
wind cell's errors are the largest, so it weighs most; scoring each cell relative to the
default gains instead (equal weights) selects the same gains (recomputed from the sweep CSV).

Writes ``cotransport_env/data/configs/baselines/integral_tuned.yaml`` (the gains, loaded by
:func:`load_gains`, plus the sweep's settings and scores) and
``cotransport_env/data/configs/baselines/integral_sweep.csv`` (every candidate).
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cotransport_env.package_data import CONFIG_DIR
from train.common import TRAIN_SEED_BASE, cli, dataclass_parser

if TYPE_CHECKING:
    from baselines.integral import IntegralGains

# The controller, NumPy and YAML are imported in the functions that use them, so that
# ``--help`` answers before the numerical core is loaded (``load_gains`` is also a library
# function of the trainers and the evaluation).

TUNED_PATH = CONFIG_DIR / "baselines" / "integral_tuned.yaml"
TUNE_SEED = TRAIN_SEED_BASE
KIP_GRID = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0)  # below the Routh bound kp kv / m = 12 N/(m s)
KIR_GRID = (2.5, 5.0, 10.0, 20.0, 40.0)
FORCE_LIMITS = (1.0, 2.0, 4.0)
TORQUE_LIMITS = (0.15, 0.3, 0.6)
REFINE = (0.7, 1.0, 1.4)


def load_gains(path: str | Path = TUNED_PATH) -> IntegralGains:
    """The ``integral`` section of a tuned-gains YAML as :class:`IntegralGains`."""
    import yaml

    from baselines.integral import OPTIONAL_GAINS, IntegralGains
    from cotransport_env.config import ConfigError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tuned integral gains {str(path)!r}: no such file (run "
                                "train/tune_integral.py)")
    data = yaml.safe_load(path.read_text()) or {}
    gains = data.get("integral") if isinstance(data, dict) else None
    names, optional = {f.name for f in fields(IntegralGains)}, OPTIONAL_GAINS
    if not isinstance(gains, dict) or not names - optional <= set(gains) <= names:
        raise ConfigError(f"{path}: 'integral' must map exactly {sorted(names - optional)} "
                          f"(and optionally {sorted(optional)}) to numbers, got {gains!r}")
    try:
        return IntegralGains(**gains)
    except ValueError as err:
        raise ConfigError(f"{path}: integral.{err}") from None


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = 20  # per cell and candidate
    out: str = str(TUNED_PATH)  # the tuned-gains YAML (the sweep CSV goes beside it)
    progress_bar: bool = True  # a tqdm bar of the candidates


def tuning_cells() -> list:
    """The cells the gains are tuned on (module docstring)."""
    from train.evaluation.suite import Cell, load_suite

    gen = {c.name: c for c in load_suite("generalisation").cells}
    return [Cell("paper_robust", "paper_robust"), gen["n6"], gen["wind"]]


def score(gains: IntegralGains, cells: list, seeds: list[int],
          make: Callable[[object], object] | None = None) -> dict[str, float]:
    """Per-cell ``(rms + steady rms) / 2`` (m) and their mean ``objective``; ``make(cfg)``
    builds the policy (default: the integral controller with ``gains``)."""
    import numpy as np

    from baselines.integral import IntegralWrenchController
    from cotransport_env.rollout import run_episodes

    out = {}
    for cell in cells:
        cfg = cell.config()
        policy = IntegralWrenchController.from_config(cfg, gains) if make is None else make(cfg)
        m = run_episodes(cfg, policy, seeds).metrics()
        out[f"{cell.name}_rms"] = float(np.mean(m["rms_pos"]))
        out[f"{cell.name}_ss_rms"] = float(np.mean(m["ss_rms_pos"]))
    per_cell = [(out[f"{c.name}_rms"] + out[f"{c.name}_ss_rms"]) / 2 for c in cells]
    return out | {"objective": float(np.mean(per_cell))}


def sweep(args: Args) -> tuple[IntegralGains, list[dict]]:
    """The three stages of the module docstring; returns the best gains and every row."""
    from tqdm.auto import tqdm

    from baselines.integral import IntegralGains

    cells, seeds = tuning_cells(), [TUNE_SEED + k for k in range(args.episodes)]
    rows: list[dict] = []
    bar = tqdm(total=len(KIP_GRID) * len(KIR_GRID) + len(FORCE_LIMITS) * len(TORQUE_LIMITS)
               + len(REFINE) ** 2, desc="tune integral", disable=not args.progress_bar)

    def run(stage: int, g: IntegralGains) -> None:
        if not any(r["gains"] == g for r in rows):
            rows.append({"stage": stage, "gains": g} | score(g, cells, seeds))
        bar.update()
        bar.set_postfix(best=f"{1e3 * min(r['objective'] for r in rows):.2f} mm")

    best = lambda: min(rows, key=lambda r: r["objective"])["gains"]  # noqa: E731
    run(0, IntegralGains())
    for kip in KIP_GRID:
        for kiR in KIR_GRID:
            run(1, IntegralGains(kip, kiR))
    g1 = best()
    for fl in FORCE_LIMITS:
        for tl in TORQUE_LIMITS:
            run(2, IntegralGains(g1.kip, g1.kiR, fl, tl))
    g2 = best()
    for a in REFINE:
        for b in REFINE:
            run(3, IntegralGains(round(g2.kip * a, 3), round(g2.kiR * b, 3), g2.force_limit,
                                 g2.torque_limit))
    bar.close()
    return best(), rows


def write(args: Args, gains: IntegralGains, rows: list[dict], wall: float) -> None:
    """The tuned YAML and the sweep CSV (see the module docstring)."""
    import yaml

    from baselines.integral import IntegralGains
    from cotransport_env.files import write_text

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    default = next(r for r in rows if r["gains"] == IntegralGains())
    tuned = next(r for r in rows if r["gains"] == gains)
    cells = [c.name for c in tuning_cells()]
    doc = {
        "integral": asdict(gains),
        "sweep": {
            "command": "nice -n 10 python train/tune_integral.py"
                       + (f" --episodes {args.episodes}" if args.episodes != 20 else ""),
            "cells": cells, "seeds": f"{TUNE_SEED} .. {TUNE_SEED + args.episodes - 1}",
            "objective": "mean over cells of (whole-episode RMS + last-half RMS) / 2 of |e_p|, m",
            "candidates": len(rows), "wall_s": round(wall, 1),
            "default": {k: round(v, 6) for k, v in default.items() if k not in ("stage", "gains")},
            "tuned": {k: round(v, 6) for k, v in tuned.items() if k not in ("stage", "gains")},
        },
    }
    head = ("# IntegralGains tuned by train/tune_integral.py on training seeds only (see its\n"
            "# docstring); loaded by train.tune_integral.load_gains. Regenerate, do not edit.\n")
    write_text(out, head + yaml.safe_dump(doc, sort_keys=False))
    write_text(out.with_name("integral_sweep.csv"),
               sweep_csv(rows, ["kip", "kiR", "force_limit", "torque_limit"]))


def sweep_csv(rows: list[dict], names: list[str]) -> str:
    """A sweep's candidates as CSV: the stage, the gains ``names`` of each candidate's
    ``gains``, then its measured columns (6 significant digits)."""
    keys = [k for k in rows[0] if k not in ("stage", "gains")]
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(["stage"] + names + keys)
    for r in rows:
        w.writerow([r["stage"]] + [getattr(r["gains"], n) for n in names]
                   + [f"{r[k]:.6g}" for k in keys])
    return f.getvalue()


def run_tuner(args_type: type, doc: str, sweep: Callable, write: Callable,
              argv: list[str] | None, check: Callable[[Any], None] | None = None,
              ) -> tuple[Any, Any, list[dict]]:
    """Parse ``argv`` into ``args_type`` (``--episodes`` >= 1; ``check(args)`` raises
    ValueError on the tuner's own bad options), run ``sweep(args)`` and
    ``write(args, gains, rows, seconds)``; returns ``(args, gains, rows)``.  Both tuners'
    command."""
    p = dataclass_parser(args_type, doc.split("\n")[0])
    args = args_type(**vars(p.parse_args(argv)))
    if args.episodes < 1:
        p.error(f"--episodes {args.episodes}; allowed: an integer >= 1")
    if check is not None:
        try:
            check(args)
        except ValueError as err:
            p.error(str(err))
    start = time.perf_counter()
    gains, rows = sweep(args)
    write(args, gains, rows, time.perf_counter() - start)
    return args, gains, rows


def main(argv: list[str] | None = None) -> IntegralGains:
    """Run the sweep and write its results; returns the tuned gains."""
    args, gains, rows = run_tuner(Args, __doc__, sweep, write, argv)
    print(f"tuned {gains} (objective {1e3 * min(r['objective'] for r in rows):.3f} mm, default "
          f"{1e3 * rows[0]['objective']:.3f} mm); wrote {args.out}")
    return gains


def console() -> None:
    """The command: ``python train/tune_integral.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()
