"""Tune the wrench observer (``baselines.observer.ObserverGains``) and the torque clamp of the
integral controller below it, on training seeds only.

    nice -n 10 python train/tune_observer.py [--jobs 2]

The observer sits on the tuned integral controller
(``cotransport_env/data/configs/baselines/integral_tuned.yaml``; its gains are kept but for
its torque clamp ``IntegralGains.torque_limit``).  Two stages:

1. a grid over the cut-off ``cutoff_hz`` (Hz, 2 3) x the leak ``leak`` (1/s, 1 2 4) x the
   estimate's x/y torque clamp ``torque_limit`` (N m, 1 2 3) x ``integral_seen`` (whether the
   command the observer subtracts holds the robot's own integral terms;
   ``baselines.observer``) x the integral's torque clamp (N m, 0.6 2), the other observer
   fields at their defaults (``force_limit`` 2 N, ``yaw_limit`` 0.05 N m): 72 candidates;
2. at the best of it, the leak (x0.5, x1, x2) x the estimate's torque clamp (x0.75, x1,
   x1.25).

The two clamps are searched together because a layout off the ring needs a static torque
that only their sum can cancel (``benchmarks/layout_crashes.py``: every random_layout crash
needs more than the 1.6 N m of the clamps tuned before them, 1.0 + 0.6); ``integral_seen``
is crossed with them because it decides which of the two carries a constant torque.

Every candidate flies the same episodes, seeds ``TUNE_SEED + k`` (the training range, as
``train/tune_integral.py``): ``--episodes`` (8) per cell, ``--layout-episodes`` (24) in the
cells whose layout is drawn per episode (``LAYOUT_CELLS``; one layout is one draw of the
cell's hardest factor, so those cells need more of them).  The cells are ``paper_robust``,
``n6`` and ``wind`` the integral was tuned on, plus ``ring_jitter``, ``ring_spread``,
``random_layout`` and ``n5_saturated`` of ``cotransport_env/data/configs/suites/stress.yaml``.
Objective: the geometric mean over cells of ``(whole-episode RMS + last-half RMS) / 2`` of
``|e_p|`` (crashes charged as everywhere), so that each cell counts by its relative change: an
arithmetic mean would be decided by random_layout's 0.3-0.5 m alone.

Writes ``cotransport_env/data/configs/baselines/observer_tuned.yaml`` (loaded by
:func:`load_observer` and, with its ``integral`` section, :func:`load_observer_base`) and
``observer_sweep.csv`` beside it (every candidate).

``--cutoffs``, ``--leaks``, ``--torque-limits``, ``--integral-torque-limits`` replace the first
stage's grids and ``--cells`` the stress-suite cells added to the first four; with any of them,
or a changed ``--episodes`` / ``--layout-episodes``, ``--out`` must name a file other than the
shipped YAML.  ``--jobs`` flies candidates in parallel processes and changes no number.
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
    from baselines.observer import ObserverBase, ObserverGains

OBSERVER_PATH = CONFIG_DIR / "baselines" / "observer_tuned.yaml"
CUTOFFS = (2.0, 3.0)
LEAKS = (1.0, 2.0, 4.0)
TORQUE_LIMITS = (1.0, 2.0, 3.0)
INTEGRAL_TORQUE_LIMITS = (0.6, 2.0)
SEEN = (True, False)
LEAK_FACTORS = (0.5, 1.0, 2.0)
CLAMP_FACTORS = (0.75, 1.0, 1.25)
BASE_CELLS = ("paper_robust", "n6", "wind", "ring_jitter")
ADDED_CELLS = ("ring_spread", "random_layout", "n5_saturated")
LAYOUT_CELLS = ("ring_jitter", "ring_spread", "random_layout")
EPISODES, LAYOUT_EPISODES = 8, 24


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


def load_observer_base(path: str | Path = OBSERVER_PATH) -> ObserverBase:
    """The observer of a tuner YAML on its integral controller: the ``integral`` section's
    gains, or ``integral_tuned.yaml``'s when the file has none (a YAML of an older tuner).  The
    ``observer`` row of ``train/evaluate.py`` and the ``observer`` base of PPO fly this."""
    import yaml

    from baselines.integral import IntegralGains
    from baselines.observer import ObserverBase
    from cotransport_env.config import ConfigError
    from train.tune_integral import load_gains

    observer = load_observer(path)
    section = (yaml.safe_load(Path(path).read_text()) or {}).get("integral")
    if section is None:
        return ObserverBase(load_gains(TUNED_PATH), observer)
    try:
        return ObserverBase(IntegralGains(**section), observer)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{path}: integral: {err}") from None


@dataclass
class Args:
    """Command-line arguments."""

    episodes: int = EPISODES  # per cell and candidate (the layout cells: --layout-episodes)
    layout_episodes: int = LAYOUT_EPISODES  # per candidate in each of LAYOUT_CELLS
    out: str = str(OBSERVER_PATH)  # the tuned YAML (the sweep CSV goes beside it)
    jobs: int = 1  # processes flying candidates (no number depends on it)
    progress_bar: bool = True  # a tqdm bar of the candidates
    cutoffs: list[str] = field(default_factory=list)  # Hz, the first stage's cut-offs (2 3)
    leaks: list[str] = field(default_factory=list)  # 1/s, the first stage's leaks (1 2 4)
    torque_limits: list[str] = field(default_factory=list)
    """N m, the first stage's x/y torque clamps of the estimate (default 1 2 3)"""
    integral_torque_limits: list[str] = field(default_factory=list)
    """N m, the integral's torque clamps crossed with the first stage (default 0.6 2)"""
    cells: list[str] = field(default_factory=list)
    """stress-suite cells tuned on besides paper_robust, n6, wind, ring_jitter (default
    ring_spread random_layout n5_saturated)"""


@dataclass(frozen=True)
class Grid:
    """The first stage's grids, the added cells and the episode counts; the defaults are the
    shipped tuning's (module docstring)."""

    cutoffs: tuple[float, ...] = CUTOFFS
    leaks: tuple[float, ...] = LEAKS
    torque_limits: tuple[float, ...] = TORQUE_LIMITS
    integral_torque_limits: tuple[float, ...] = INTEGRAL_TORQUE_LIMITS
    cells: tuple[str, ...] = ADDED_CELLS
    episodes: int = EPISODES
    layout_episodes: int = LAYOUT_EPISODES

    @property
    def is_default(self) -> bool:
        return self == Grid()

    def seeds(self, cell: str) -> list[int]:
        """The training seeds cell ``cell`` flies, ``TUNE_SEED + k``."""
        n = self.layout_episodes if cell in LAYOUT_CELLS else self.episodes
        return [TUNE_SEED + k for k in range(n)]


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


def _stress_cells() -> dict:
    """The stress suite's cells by name.  Its layout cells draw layouts off the ring on purpose,
    so ``load_suite``'s LayoutWarning about them says nothing here."""
    import warnings

    from cotransport_env.envs.checks import LayoutWarning
    from train.evaluation.suite import load_suite

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LayoutWarning)
        return {c.name: c for c in load_suite("stress").cells}


def make_grid(args: Args) -> Grid:
    """The :class:`Grid` of ``args``' options (an empty option keeps its default); a
    ValueError names the option and its allowed values."""
    stress = [name for name in _stress_cells() if name not in BASE_CELLS]
    for name in args.cells:
        if name not in stress:
            raise ValueError(f"--cells {name!r}; allowed: cells of the stress suite not tuned "
                             f"on already, {stress}")
    for flag, n in (("--layout-episodes", args.layout_episodes), ("--jobs", args.jobs)):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"{flag} {n!r}; allowed: an integer >= 1")
    given = {
        "cutoffs": _numbers("--cutoffs", args.cutoffs, 0.0, strict=True),
        "leaks": _numbers("--leaks", args.leaks, 0.0, strict=False),
        "torque_limits": _numbers("--torque-limits", args.torque_limits, 0.0, strict=False),
        "integral_torque_limits": _numbers("--integral-torque-limits",
                                           args.integral_torque_limits, 0.0, strict=False),
        "cells": tuple(dict.fromkeys(args.cells)),
    }
    grid = Grid(**{k: v for k, v in given.items() if v}, episodes=args.episodes,
                layout_episodes=args.layout_episodes)
    if not grid.is_default and Path(args.out).resolve() == OBSERVER_PATH.resolve():
        raise ValueError(f"--out {args.out}: the shipped observer YAML is the default grid's; "
                         "allowed with a changed grid: any other path")
    return grid


def check_args(args: Args) -> None:
    """``run_tuner``'s check of the options beyond ``--episodes`` (see :func:`make_grid`)."""
    make_grid(args)


def tuning_cells(extra: tuple[str, ...] = ADDED_CELLS) -> list:
    """The cells the observer is tuned on (module docstring): the integral's, ``ring_jitter``,
    then the stress-suite cells ``extra``."""
    from train.tune_integral import tuning_cells as integral_cells

    stress = _stress_cells()
    return integral_cells() + [stress["ring_jitter"]] + [stress[n] for n in extra]


def candidates(grid: Grid = Grid()) -> list[ObserverGains]:
    """The first stage's observer gains (module docstring)."""
    from baselines.observer import ObserverGains

    return [ObserverGains(cutoff_hz=c, leak=lk, torque_limit=t, integral_seen=seen)
            for c, lk, t, seen in itertools.product(grid.cutoffs, grid.leaks,
                                                    grid.torque_limits, SEEN)]


def integrals(grid: Grid, tuned: IntegralGains) -> list[IntegralGains]:
    """The integral gains under the observer: ``tuned`` with each of the grid's torque
    clamps."""
    return [dataclasses.replace(tuned, torque_limit=t) for t in grid.integral_torque_limits]


def refinements(best: ObserverGains) -> list[ObserverGains]:
    """The second stage's grid around the first stage's ``best`` (module docstring)."""
    return [dataclasses.replace(best, leak=best.leak * a, torque_limit=best.torque_limit * b)
            for a, b in itertools.product(LEAK_FACTORS, CLAMP_FACTORS)]


def objective(measured: dict[str, float], cells: list[str]) -> float:
    """The geometric mean over ``cells`` of ``(rms + steady rms) / 2`` (m) of ``measured``
    (``{cell}_rms``, ``{cell}_ss_rms``)."""
    per_cell = [(measured[f"{c}_rms"] + measured[f"{c}_ss_rms"]) / 2 for c in cells]
    return math.exp(sum(math.log(x) for x in per_cell) / len(per_cell))


def score(g: ObserverGains, integral: IntegralGains, grid: Grid) -> dict[str, float]:
    """Candidate ``(g, integral)`` flown on the grid's cells and seeds: each cell's whole and
    steady RMS (m, ``train.tune_integral.score``'s) and the :func:`objective`."""
    from baselines.observer import ObserverWrenchController
    from train import tune_integral

    def make(cfg: object) -> ObserverWrenchController:
        return ObserverWrenchController.from_config(cfg, integral, observer=g)

    out: dict[str, float] = {}
    cells = tuning_cells(grid.cells)
    for cell in cells:
        flown = tune_integral.score(integral, [cell], grid.seeds(cell.name), make)
        out |= {k: v for k, v in flown.items() if k != "objective"}
    return out | {"objective": objective(out, [c.name for c in cells])}


def sweep(args: Args) -> tuple[ObserverGains, list[dict]]:
    """Every candidate scored, stage by stage (``--jobs`` processes fly a stage's candidates
    at once); returns the best and every row."""
    from tqdm.auto import tqdm

    from train.tune_integral import load_gains

    grid = make_grid(args)
    rows: list[dict] = []
    first = list(itertools.product(candidates(grid), integrals(grid, load_gains(TUNED_PATH))))
    bar = tqdm(total=len(first) + len(LEAK_FACTORS) * len(CLAMP_FACTORS), desc="tune observer",
               disable=not args.progress_bar)
    pool = None
    if args.jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn"))

    def run(stage: int, pairs: list[tuple]) -> None:
        new: list[tuple] = []
        for p in pairs:
            if p not in new and not any((r["gains"], r["integral"]) == p for r in rows):
                new.append(p)
        flights = ([g for g, _ in new], [integral for _, integral in new], [grid] * len(new))
        results = (map if pool is None else pool.map)(score, *flights)
        for (g, integral), measured in zip(new, results, strict=True):
            rows.append({"stage": stage, "gains": g, "integral": integral} | measured)
            bar.update()
            bar.set_postfix(best=f"{1e3 * min(r['objective'] for r in rows):.2f} mm")
        bar.update(len(pairs) - len(new))

    try:
        run(1, first)
        top = min(rows, key=lambda r: r["objective"])
        run(2, [(g, top["integral"]) for g in refinements(top["gains"])])
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    return min(rows, key=lambda r: r["objective"])["gains"], rows


def _measured(row: dict) -> dict:
    """A sweep row's measured columns."""
    return {k: v for k, v in row.items() if k not in ("stage", "gains", "integral")}


def _command(args: Args) -> str:
    """The command line that reproduces ``args``' sweep (the output file and ``--jobs``
    aside)."""
    words = ["nice -n 10 python train/tune_observer.py"]
    for name, default in (("episodes", EPISODES), ("layout_episodes", LAYOUT_EPISODES)):
        if getattr(args, name) != default:
            words.append(f"--{name.replace('_', '-')} {getattr(args, name)}")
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
    cells = [c.name for c in tuning_cells(grid.cells)]
    doc = {
        "observer": asdict(gains),
        "integral": {k: v for k, v in asdict(tuned["integral"]).items() if v is not None},
        "sweep": {
            "command": _command(args),
            "integral": "configs/baselines/integral_tuned.yaml (relative to the data folder), "
                        "its torque_limit tuned here",
            "cells": cells,
            "seeds": {c: f"{TUNE_SEED} .. {TUNE_SEED + len(grid.seeds(c)) - 1}" for c in cells},
            "objective": "geometric mean over cells of (whole-episode RMS + last-half RMS) / 2 "
                         "of |e_p|, m",
            "candidates": len(rows), "wall_s": round(wall, 1),
            "tuned": {k: round(v, 6) for k, v in _measured(tuned).items()},
        },
    }
    rows = [{"stage": r["stage"], "gains": r["gains"],
             "integral_torque_limit": r["integral"].torque_limit} | _measured(r) for r in rows]
    head = ("# ObserverGains and the integral's torque clamp tuned by train/tune_observer.py on\n"
            "# training seeds only (see its docstring); loaded by\n"
            "# train.tune_observer.load_observer_base. Regenerate, do not edit.\n")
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
