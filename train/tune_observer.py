"""Tune the wrench observer (``baselines.observer.ObserverGains``) on training seeds only.

    nice -n 10 python train/tune_observer.py

The observer sits on the tuned integral controller
(``cotransport_env/data/configs/baselines/integral_tuned.yaml``, kept as it is).  Two stages: a
grid over the cut-off ``cutoff_hz`` (Hz) x the leak ``leak`` (1/s) x the x/y torque clamp
``torque_limit`` (N m), the other fields at their defaults (``integral_seen`` True,
``force_limit`` 2 N, ``yaw_limit`` 0.05 N m); then, at the best of it, the leak (x0.5, x1, x2)
x ``integral_seen`` (whether the command the observer subtracts holds the robot's own integral
terms; ``baselines.observer``).  Every candidate flies the same episodes, seeds
``TUNE_SEED + k`` (the training range, as ``train/tune_integral.py``), in the cells
``paper_robust``, ``n6`` and ``wind`` the integral was tuned on, plus ``ring_jitter`` of
``cotransport_env/data/configs/suites/stress.yaml`` (layouts off the ring, where the
observer's measured shortfall matters most).  Objective: ``train.tune_integral.score``'s, the
mean over cells of ``(whole-episode RMS + last-half RMS) / 2`` of ``|e_p|``.

Writes ``cotransport_env/data/configs/baselines/observer_tuned.yaml`` (loaded by
:func:`load_observer`) and ``observer_sweep.csv`` beside it (every candidate).

Options beyond the shipped tuning (none of them given: the sweep above, unchanged):
``--cutoffs``, ``--leaks``, ``--torque-limits`` replace the first stage's grids;
``--integral-torque-limits`` crosses them with the integral's own torque clamp
(``IntegralGains.torque_limit``, N m, the other integral gains as tuned; the tuned YAML then
records the chosen ``integral`` too); ``--cells`` adds cells of the stress suite.  With any of
them ``--out`` must name a file other than the shipped YAML.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

from cotransport_env.package_data import CONFIG_DIR
from train.common import cli
from train.tune_integral import TUNE_SEED, TUNED_PATH, run_tuner, sweep_csv

if TYPE_CHECKING:
    from baselines.integral import IntegralGains
    from baselines.observer import ObserverGains

OBSERVER_PATH = CONFIG_DIR / "baselines" / "observer_tuned.yaml"
CUTOFFS = (2.0, 3.0, 5.0)
LEAKS = (0.5, 1.0, 2.0)
TORQUE_LIMITS = (0.5, 1.0)
LEAK_FACTORS = (0.5, 1.0, 2.0)
BASE_CELLS = ("paper_robust", "n6", "wind", "ring_jitter")


def load_observer(path: str | Path = OBSERVER_PATH) -> ObserverGains:
    """The ``observer`` section of a tuned-observer YAML as :class:`ObserverGains`."""
    import yaml

    from baselines.observer import ObserverGains
    from cotransport_env.config import ConfigError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tuned observer gains {str(path)!r}: no such file (run "
                                "train/tune_observer.py)")
    data = yaml.safe_load(path.read_text()) or {}
    gains = data.get("observer") if isinstance(data, dict) else None
    names = {f.name for f in fields(ObserverGains)}
    if not isinstance(gains, dict) or not set(gains) <= names:
        raise ConfigError(f"{path}: 'observer' must map some of {sorted(names)} to values, got "
                          f"{gains!r}")
    try:
        return ObserverGains(**gains)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{path}: {err}") from None


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = 8  # per cell and candidate
    out: str = str(OBSERVER_PATH)  # the tuned YAML (the sweep CSV goes beside it)
    progress_bar: bool = True  # a tqdm bar of the candidates
    cutoffs: list[str] = field(default_factory=list)  # Hz, the first stage's cut-offs (2 3 5)
    leaks: list[str] = field(default_factory=list)  # 1/s, the first stage's leaks (0.5 1 2)
    torque_limits: list[str] = field(default_factory=list)
    """N m, the first stage's x/y torque clamps of the estimate (default 0.5 1)"""
    integral_torque_limits: list[str] = field(default_factory=list)
    """N m, the integral's torque clamps crossed with the first stage (default: the tuned
    integral's 0.6 only)"""
    cells: list[str] = field(default_factory=list)
    """stress-suite cells tuned on besides paper_robust, n6, wind, ring_jitter (default none)"""


@dataclass(frozen=True)
class Grid:
    """The first stage's grids and the added cells; the defaults are the shipped tuning's
    (module docstring).  ``integral_torque_limits`` empty: the tuned integral as it is."""

    cutoffs: tuple[float, ...] = CUTOFFS
    leaks: tuple[float, ...] = LEAKS
    torque_limits: tuple[float, ...] = TORQUE_LIMITS
    integral_torque_limits: tuple[float, ...] = ()
    cells: tuple[str, ...] = ()

    @property
    def is_default(self) -> bool:
        return self == Grid()


def _numbers(flag: str, values: list, low: float, strict: bool) -> tuple[float, ...]:
    """``values`` as floats, each finite and > ``low`` (``strict``) or >= ``low``; a
    ValueError names ``flag`` and the range otherwise."""
    allowed = f"allowed: finite numbers {'>' if strict else '>='} {low:g}"
    out = []
    for v in values:
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{flag} {v!r}; {allowed}") from None
        if not math.isfinite(x) or not (x > low if strict else x >= low):
            raise ValueError(f"{flag} {v!r}; {allowed}")
        out.append(x)
    return tuple(out)


def make_grid(args: Args) -> Grid:
    """The :class:`Grid` of ``args``' options (an empty option keeps its default); a
    ValueError names the option and its allowed values."""
    from train.evaluation.suite import load_suite

    stress = [c.name for c in load_suite("stress").cells if c.name not in BASE_CELLS]
    for name in args.cells:
        if name not in stress:
            raise ValueError(f"--cells {name!r}; allowed: cells of the stress suite not tuned "
                             f"on already, {stress}")
    given = {
        "cutoffs": _numbers("--cutoffs", args.cutoffs, 0.0, strict=True),
        "leaks": _numbers("--leaks", args.leaks, 0.0, strict=False),
        "torque_limits": _numbers("--torque-limits", args.torque_limits, 0.0, strict=False),
        "integral_torque_limits": _numbers("--integral-torque-limits",
                                           args.integral_torque_limits, 0.0, strict=False),
        "cells": tuple(dict.fromkeys(args.cells)),
    }
    grid = Grid(**{k: v for k, v in given.items() if v})
    if not grid.is_default and Path(args.out).resolve() == OBSERVER_PATH.resolve():
        raise ValueError(f"--out {args.out}: the shipped observer YAML is the default grid's; "
                         "allowed with a changed grid: any other path")
    return grid


def check_args(args: Args) -> None:
    """``run_tuner``'s check of the options beyond ``--episodes`` (see :func:`make_grid`)."""
    make_grid(args)


def tuning_cells(extra: tuple[str, ...] = ()) -> list:
    """The cells the observer is tuned on (module docstring), then the stress-suite cells
    ``extra``."""
    from train.evaluation.suite import load_suite
    from train.tune_integral import tuning_cells as integral_cells

    stress = {c.name: c for c in load_suite("stress").cells}
    return integral_cells() + [stress["ring_jitter"]] + [stress[n] for n in extra]


def candidates(grid: Grid = Grid()) -> list[ObserverGains]:
    """The first stage's grid (module docstring)."""
    from baselines.observer import ObserverGains

    return [ObserverGains(cutoff_hz=c, leak=lk, torque_limit=t)
            for c, lk, t in itertools.product(grid.cutoffs, grid.leaks, grid.torque_limits)]


def integrals(grid: Grid, tuned: IntegralGains) -> list[IntegralGains]:
    """The integral gains under the observer: ``tuned`` with each of the grid's torque clamps,
    or ``tuned`` alone."""
    return [dataclasses.replace(tuned, torque_limit=t)
            for t in grid.integral_torque_limits] or [tuned]


def refinements(best: ObserverGains) -> list[ObserverGains]:
    """The second stage's grid around the first stage's ``best`` (module docstring)."""
    return [dataclasses.replace(best, leak=best.leak * a, integral_seen=seen)
            for a, seen in itertools.product(LEAK_FACTORS, (True, False))]


def sweep(args: Args) -> tuple[ObserverGains, list[dict]]:
    """Every candidate scored; returns the best and every row."""
    from tqdm.auto import tqdm

    from baselines.observer import ObserverWrenchController
    from train.tune_integral import load_gains, score

    grid = make_grid(args)
    bases = integrals(grid, load_gains(TUNED_PATH))
    first = list(itertools.product(candidates(grid), bases))
    cells, seeds = tuning_cells(grid.cells), [TUNE_SEED + k for k in range(args.episodes)]
    rows: list[dict] = []
    bar = tqdm(total=len(first) + 2 * len(LEAK_FACTORS), desc="tune observer",
               disable=not args.progress_bar)

    def run(stage: int, g: ObserverGains, integral: IntegralGains) -> None:
        if not any(r["gains"] == g and r["integral"] == integral for r in rows):
            make = lambda cfg: ObserverWrenchController.from_config(  # noqa: E731
                cfg, integral, observer=g)
            rows.append({"stage": stage, "gains": g, "integral": integral}
                        | score(integral, cells, seeds, make))
        bar.update()
        bar.set_postfix(best=f"{1e3 * min(r['objective'] for r in rows):.2f} mm")

    best = lambda: min(rows, key=lambda r: r["objective"])  # noqa: E731
    for g, integral in first:
        run(1, g, integral)
    top = best()
    for g in refinements(top["gains"]):
        run(2, g, top["integral"])
    bar.close()
    return best()["gains"], rows


def _measured(row: dict) -> dict:
    """A sweep row's measured columns."""
    return {k: v for k, v in row.items() if k not in ("stage", "gains", "integral")}


def _command(args: Args) -> str:
    """The command line that reproduces ``args``' sweep (the output file aside)."""
    words = ["nice -n 10 python train/tune_observer.py"]
    if args.episodes != 8:
        words.append(f"--episodes {args.episodes}")
    for name in ("cutoffs", "leaks", "torque_limits", "integral_torque_limits", "cells"):
        if getattr(args, name):
            words.append(f"--{name.replace('_', '-')} " + " ".join(getattr(args, name)))
    return " ".join(words)


def write(args: Args, gains: ObserverGains, rows: list[dict], wall: float) -> None:
    """The tuned YAML and the sweep CSV (see the module docstring)."""
    import yaml

    from cotransport_env.files import write_text

    grid = make_grid(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tuned = min(rows, key=lambda r: r["objective"])
    assert tuned["gains"] == gains
    doc = {
        "observer": asdict(gains),
        "sweep": {
            "command": _command(args),
            "integral": "configs/baselines/integral_tuned.yaml",  # relative to the data folder
            "cells": [c.name for c in tuning_cells(grid.cells)],
            "seeds": f"{TUNE_SEED} .. {TUNE_SEED + args.episodes - 1}",
            "objective": "mean over cells of (whole-episode RMS + last-half RMS) / 2 of |e_p|, m",
            "candidates": len(rows), "wall_s": round(wall, 1),
            "tuned": {k: round(v, 6) for k, v in _measured(tuned).items()},
        },
    }
    if grid.integral_torque_limits:
        doc = {"observer": doc["observer"], "integral": asdict(tuned["integral"])} | doc
        doc["sweep"]["integral"] += ", its torque_limit from --integral-torque-limits"
        rows = [{"stage": r["stage"], "gains": r["gains"],
                 "integral_torque_limit": r["integral"].torque_limit} | _measured(r)
                for r in rows]
    else:
        rows = [{"stage": r["stage"], "gains": r["gains"]} | _measured(r) for r in rows]
    head = ("# ObserverGains tuned by train/tune_observer.py on training seeds only (see its\n"
            "# docstring); loaded by train.tune_observer.load_observer. Regenerate, do not edit.\n")
    write_text(out, head + yaml.safe_dump(doc, sort_keys=False))
    write_text(out.with_name("observer_sweep.csv"),
               sweep_csv(rows, list(asdict(rows[0]["gains"]))))


def main(argv: list[str] | None = None) -> ObserverGains:
    """Run the sweep and write its results; returns the tuned gains."""
    args, gains, rows = run_tuner(Args, __doc__, sweep, write, argv, check=check_args)
    print(f"tuned {gains} (objective {1e3 * min(r['objective'] for r in rows):.3f} mm); "
          f"wrote {args.out}")
    return gains


def console() -> None:
    """The command: ``python train/tune_observer.py``."""
    cli(main)


if __name__ == "__main__":
    console()
