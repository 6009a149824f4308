"""The flights of ``train/outside.py`` (the scenarios, seeds and files are described there).

Imported only after the options are parsed, so that ``--help`` answers without loading the
numerical core.
"""


from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cotransport_env.files import write_json, write_text
from cotransport_env.trajectory import ORIGIN, min_snap
from cotransport_env.trajectory.polynomial import PiecewisePolynomial
from train.common import UsageError, check_integers
from train.evaluation.report import format_table, jsonable
from train.evaluation.run import file_record, make_policies, portable, seen_seeds
from train.evaluation.scoring import evaluate_suite
from train.evaluation.suite import Cell, Suite, check_flyable
from train.readme_table import table
from train.tune_integral import TUNED_PATH
from train.tune_observer import OBSERVER_PATH

if TYPE_CHECKING:
    from train.evaluation.outside_options import Args

POLICIES = ("controller", "integral_tuned", "observer", "residual")
BASELINES = ("controller", "integral_tuned", "observer")


def _mass(m: float) -> dict:
    """Payload mass (kg) with the inertia scaled from paper_8quad's 2 kg, 0.17/0.17/0.34."""
    return {"payload.mass": m, "payload.inertia": [0.085 * m, 0.085 * m, 0.17 * m]}


R = "paper_robust"
SCENARIOS = (
    # cotransport_env/data/models/README.md's table
    Cell("n9_r0.6", R, {"attachments.num_quadrotors": 9, "attachments.radius": 0.6}),
    Cell("n14_2.1kg", R, {"attachments.num_quadrotors": 14, **_mass(2.1)}),
    Cell("n7", R, {"attachments.num_quadrotors": 7}),
    Cell("circle_1.5m", R, {"reference.name": "circle", "reference.scale": 1.5,
                            "reference.period": 12.0, "reference.height": 0.3}),
    Cell("random_4242", R, {"reference.name": "random", "reference.seed": 4242,
                            "reference.scale": 1.0, "reference.height": 0.2,
                            "reference.period": 10.0}),
    Cell("wind_-y", R, {"disturbances.wind_force": [0.0, -0.4, 0.0], "disturbances.gust_std": 0.5,
                        "disturbances.gust_time_constant": 0.8}),
    Cell("hard_n10", "hard", {"attachments.num_quadrotors": 10}),
    Cell("n6_r0.6", R, {"attachments.num_quadrotors": 6, "attachments.radius": 0.6}),
    Cell("n8_2.4kg", R, _mass(2.4)),  # hover at 82 % of f_max
    Cell("n11_gusts", R, {"attachments.num_quadrotors": 11, "disturbances.gust_std": 0.4,
                          "disturbances.gust_time_constant": 0.6}),
    # issue 18
    Cell("n20", R, {"attachments.num_quadrotors": 20}),
    Cell("mass_2.6kg", R, _mass(2.6)),  # hover at 88 %
    Cell("inertia_mismatch", R, {"disturbances.inertia_error": 0.2}),  # our reading: +-20 %
    Cell("noise_x2", R, {"noise.position": 0.04, "noise.velocity": 0.02, "noise.euler": 0.006,
                         "noise.body_rate": 0.002}),
    Cell("fast_course", R, {"reference.period": 7.0}),  # our reading: 7 s laps, not 10 s
    Cell("long_60s", R, {"sim.max_steps": 6000}),
    Cell("attach_8cm", R, {"attachments.perturbation_radius": 0.08}),
    Cell("authors_course", R, {"sim.max_steps": 2400}),  # 21.4 s course, then its end held
    Cell("motor_lag_x2", R, {"quadrotor.motor_time_constant": 0.04}),  # 2x hard's 20 ms
    Cell("wind_const_x", R, {"disturbances.wind_force": [0.3, 0.0, 0.0]}),  # no gusts
    Cell("wind_mean", R, {"disturbances.wind_force": [0.5, 0.3, 0.0]}),  # the wind cell's mean
    Cell("n5_fmax_min", R, {"attachments.num_quadrotors": 5, "quadrotor.f_max": 1.04}),  # 94 %
)

# The authors' keyframes "003" (m, their frame is ours: inertial, z down, starting at 0) and the
# segment times of their traj_time_opt.npz (s).
AUTHORS_WAYPOINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.8, -1.0], [2.0, 1.5, -2.0],
                              [1.0, 3.0, -1.0], [-1.0, 5.0, -0.5], [0.0, 7.0, -1.0]])
AUTHORS_DURATIONS = np.array([5.18718295, 2.77104695, 5.3, 2.86980566, 5.28742584])


def authors_course() -> PiecewisePolynomial:
    """The authors' course (module docstring) as a min-snap trajectory from ``ORIGIN``."""
    return min_snap(ORIGIN + AUTHORS_WAYPOINTS, AUTHORS_DURATIONS)



def outside_suite(names: list[str], episodes: int) -> Suite:
    """The scenarios named (all if none) as one suite, each cell loaded and hover-checked."""
    known = {c.name: c for c in SCENARIOS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UsageError(f"--only {' '.join(unknown)}: unknown scenario; allowed: "
                         f"{', '.join(known)}")
    cells = tuple(known[n] for n in dict.fromkeys(names)) if names else SCENARIOS
    for cell in cells:
        check_flyable(cell.config(), cell.name)
    return Suite("outside", cells, "scenarios outside data/configs/ (train/outside.py)",
                 episodes=episodes)


def run(args: Args) -> dict:
    """Fly the suite and write the outputs (module docstring); returns the results."""
    if args.smoke:
        args.episodes, args.steps, args.only = 2, 50, args.only[:1] or [SCENARIOS[0].name]
    check_integers(args, {"episodes": 1, "seed": 0} | ({} if args.steps is None
                                                       else {"steps": 1}))
    suite = outside_suite(args.only, args.episodes)
    models, records = {"residual": args.model}, {}
    try:
        policies = make_policies(list(POLICIES), models, records)
    except (FileNotFoundError, ValueError) as err:
        raise UsageError(f"--model: {err}") from None
    courses = {n: authors_course() for n in ("authors_course",)
               if n in {c.name for c in suite.cells}}
    results, _ = evaluate_suite(suite, policies, args.episodes, args.seed, args.steps,
                                BASELINES, args.progress_bar, (), seen_seeds(list(POLICIES),
                                                                             models), courses)
    markdown = table(results)
    print(markdown)
    out = Path(args.out)
    meta = {"models": records | {"integral_tuned": file_record(TUNED_PATH),
                                 "observer": file_record(OBSERVER_PATH)},
            "args": asdict(args) | {"model": portable(args.model), "out": portable(out)},
            "scenarios": {c.name: {"base": c.base, "overrides": c.overrides}
                          | ({"course": "authors (train/outside.py)"} if c.name in courses
                             else {}) for c in suite.cells}}
    write_text(out / "table.md", markdown + "\n")
    write_text(out / "table.txt", format_table(results, BASELINES) + "\n")
    write_json(out / "results.json", jsonable(meta | {"results": results}))
    return results


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
