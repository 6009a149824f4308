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
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from cotransport_env.package_data import CONFIG_DIR
from train.common import cli
from train.tune_integral import TUNE_SEED, TUNED_PATH, run_tuner, sweep_csv

if TYPE_CHECKING:
    from baselines.observer import ObserverGains

OBSERVER_PATH = CONFIG_DIR / "baselines" / "observer_tuned.yaml"
CUTOFFS = (2.0, 3.0, 5.0)
LEAKS = (0.5, 1.0, 2.0)
TORQUE_LIMITS = (0.5, 1.0)
LEAK_FACTORS = (0.5, 1.0, 2.0)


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


def tuning_cells() -> list:
    """The cells the observer is tuned on (module docstring)."""
    from train.evaluation.suite import load_suite
    from train.tune_integral import tuning_cells as integral_cells

    stress = {c.name: c for c in load_suite("stress").cells}
    return integral_cells() + [stress["ring_jitter"]]


def candidates() -> list[ObserverGains]:
    """The grid of the module docstring."""
    from baselines.observer import ObserverGains

    return [ObserverGains(cutoff_hz=c, leak=lk, torque_limit=t)
            for c, lk, t in itertools.product(CUTOFFS, LEAKS, TORQUE_LIMITS)]


def refinements(best: ObserverGains) -> list[ObserverGains]:
    """The second stage's grid around the first stage's ``best`` (module docstring)."""
    return [dataclasses.replace(best, leak=best.leak * a, integral_seen=seen)
            for a, seen in itertools.product(LEAK_FACTORS, (True, False))]


def sweep(args: Args) -> tuple[ObserverGains, list[dict]]:
    """Every candidate scored; returns the best and every row."""
    from tqdm.auto import tqdm

    from baselines.observer import ObserverWrenchController
    from train.tune_integral import load_gains, score

    integral = load_gains(TUNED_PATH)
    cells, seeds = tuning_cells(), [TUNE_SEED + k for k in range(args.episodes)]
    rows: list[dict] = []
    bar = tqdm(total=len(candidates()) + 2 * len(LEAK_FACTORS), desc="tune observer",
               disable=not args.progress_bar)

    def run(stage: int, g: ObserverGains) -> None:
        if not any(r["gains"] == g for r in rows):
            make = lambda cfg: ObserverWrenchController.from_config(  # noqa: E731
                cfg, integral, observer=g)
            rows.append({"stage": stage, "gains": g} | score(integral, cells, seeds, make))
        bar.update()

    best = lambda: min(rows, key=lambda r: r["objective"])["gains"]  # noqa: E731
    for g in candidates():
        run(1, g)
    for g in refinements(best()):
        run(2, g)
    bar.close()
    return best(), rows


def write(args: Args, gains: ObserverGains, rows: list[dict], wall: float) -> None:
    """The tuned YAML and the sweep CSV (see the module docstring)."""
    import yaml

    from cotransport_env.files import write_text

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tuned = next(r for r in rows if r["gains"] == gains)
    doc = {
        "observer": asdict(gains),
        "sweep": {
            "command": "nice -n 10 python train/tune_observer.py"
                       + (f" --episodes {args.episodes}" if args.episodes != 8 else ""),
            "integral": "configs/baselines/integral_tuned.yaml",  # relative to the data folder
            "cells": [c.name for c in tuning_cells()],
            "seeds": f"{TUNE_SEED} .. {TUNE_SEED + args.episodes - 1}",
            "objective": "mean over cells of (whole-episode RMS + last-half RMS) / 2 of |e_p|, m",
            "candidates": len(rows), "wall_s": round(wall, 1),
            "tuned": {k: round(v, 6) for k, v in tuned.items() if k not in ("stage", "gains")},
        },
    }
    head = ("# ObserverGains tuned by train/tune_observer.py on training seeds only (see its\n"
            "# docstring); loaded by train.tune_observer.load_observer. Regenerate, do not edit.\n")
    write_text(out, head + yaml.safe_dump(doc, sort_keys=False))
    write_text(out.with_name("observer_sweep.csv"),
               sweep_csv(rows, list(asdict(rows[0]["gains"]))))


def main(argv: list[str] | None = None) -> ObserverGains:
    """Run the sweep and write its results; returns the tuned gains."""
    args, gains, rows = run_tuner(Args, __doc__, sweep, write, argv)
    print(f"tuned {gains} (objective {1e3 * min(r['objective'] for r in rows):.3f} mm); "
          f"wrote {args.out}")
    return gains


def console() -> None:
    """The command: ``python train/tune_observer.py``."""
    cli(main)


if __name__ == "__main__":
    console()
