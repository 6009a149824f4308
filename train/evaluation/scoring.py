"""Flying a suite (``train.evaluation.suite``) and scoring it: every policy on every cell, on the
same seeds, so that comparisons are paired by seed, over every episode (a crash counts,
``cotransport_env.metrics``); the paired differences against the baselines and the share of the
gap closed towards the centralised references.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass

import numpy as np

from cotransport_env import metrics
from cotransport_env.config import Config
from cotransport_env.rollout import run_episodes
from cotransport_env.sim.broadcast import Trajectory
from train.common import SUITE_SEED
from train.evaluation.flights import worker_policy
from train.evaluation.suite import Cell, Suite, check_seeds, load_suite, worst_hover_fraction

PolicyFactory = Callable[[Config], object]


@dataclass
class CellRun:
    """One policy on one cell: per-episode metrics and per-step mean curves.

    Attributes:
        values: metric name -> (K,) per-episode values (``metrics.episode_metrics``).
        time: (T,) s; pos_error, att_error: (K, T) per-step errors (for plots).
        wall: s, wall time of the flights.
    """

    values: dict[str, np.ndarray]
    time: np.ndarray
    pos_error: np.ndarray
    att_error: np.ndarray
    wall: float


def fly_cell(suite: Suite, cell: Cell, factory: PolicyFactory, seeds: list[int],
             steps: int | None = None, trajectory: Trajectory | None = None) -> CellRun:
    """Fly ``factory(cfg)`` on every episode of a cell (one batch per course), following
    ``trajectory`` instead of the cell's reference when given."""
    parts, start = [], time.perf_counter()
    for cfg, part in cell.groups(seeds):
        ep = run_episodes(cfg, factory(cfg), part, steps, trajectory)
        parts.append((ep.metrics(suite.steady_fraction, None, suite.settle_threshold), ep))
    values = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    return CellRun(values, parts[0][1].time, np.concatenate([p[1].pos_error for p in parts]),
                   np.concatenate([p[1].att_error for p in parts]), time.perf_counter() - start)


def fly_run(suite: Suite, cell: Cell, name: str, seeds: list[int], steps: int | None,
            trajectory: Trajectory | None) -> CellRun:
    """:func:`fly_cell` in a worker process, with its factory ``name``
    (``train.evaluation.flights.worker_policy``)."""
    return fly_cell(suite, cell, worker_policy(name), seeds, steps, trajectory)


COMPARED = ("rms_pos", "ss_rms_pos", "max_pos")


def compare(runs: dict[str, CellRun], baselines: tuple[str, ...]) -> dict:
    """Paired differences ``policy - baseline`` (same seeds, every episode a pair) of
    :data:`COMPARED`, for every policy against every baseline, and against the better baseline
    per metric (``best``: the baseline with the lower mean in this cell)."""
    base = [b for b in baselines if b in runs]
    out: dict = {}
    for p in runs:
        for b in base:
            if b != p:
                out[f"{p} - {b}"] = {m: vars(metrics.paired_difference(
                    runs[p].values[m], runs[b].values[m])) for m in COMPARED}
    best = {m: min(base, key=lambda b: np.mean(runs[b].values[m])) for m in COMPARED} \
        if base else {}
    for p in runs:
        if p not in base and best:
            out[f"{p} - best"] = {m: vars(metrics.paired_difference(
                runs[p].values[m], runs[best[m]].values[m])) | {"baseline": best[m]}
                for m in COMPARED}
    return out


GAP_METRICS = ("rms_pos", "ss_rms_pos")


def gap_table(runs: dict[str, CellRun], baselines: tuple[str, ...],
              references: tuple[str, ...]) -> dict:
    """Share of the gap closed (``metrics.gap_closed``) of every policy that is neither a
    baseline nor a reference, per metric of :data:`GAP_METRICS`: between the better baseline
    and the better reference (``baselines.centralised`` rows) of this cell, by their means.

    Returns ``{policy: {metric: {share, mean, baseline, baseline_mean, reference,
    reference_mean}}}`` (``share`` NaN where not defined); empty without a baseline and a
    reference among ``runs``."""
    base = [b for b in baselines if b in runs]
    refs = [r for r in references if r in runs]
    if not base or not refs:
        return {}
    mean = {p: {m: float(np.mean(r.values[m])) for m in GAP_METRICS} for p, r in runs.items()}
    out: dict = {}
    for p in runs:
        if p in base or p in refs:
            continue
        out[p] = {}
        for m in GAP_METRICS:
            b = min(base, key=lambda n: mean[n][m])
            c = min(refs, key=lambda n: mean[n][m])
            out[p][m] = {"share": metrics.gap_closed(mean[p][m], mean[b][m], mean[c][m]),
                         "mean": mean[p][m], "baseline": b, "baseline_mean": mean[b][m],
                         "reference": c, "reference_mean": mean[c][m]}
    return out


def evaluate_suite(suite: Suite | str, policies: dict[str, PolicyFactory],
                   episodes: int | None = None, seed0: int = SUITE_SEED,
                   steps: int | None = None, baselines: tuple[str, ...] = (),
                   progress: bool = True, references: tuple[str, ...] = (),
                   seen: Mapping[str, Mapping[str, range]] | None = None,
                   trajectories: Mapping[str, Trajectory] | None = None,
                   pool: Executor | None = None,
                   ) -> tuple[dict, dict[str, dict[str, CellRun]]]:
    """Every policy on every cell of a suite, on the same seeds.

    Args:
        suite: a :class:`Suite` or a suite name/path (:func:`load_suite`).
        policies: name -> factory ``cfg -> policy`` (the rollout convention).
        episodes: per cell and policy (default the suite's, 50); seed0: first seed.
        steps: control steps per episode (default each cell's ``sim.max_steps``).
        baselines: names in ``policies`` that the others are compared against.
        progress: a tqdm bar over (cell, policy).
        references: names in ``policies`` of centralised-information references (the upper
            row, not policies of the setting): each other non-baseline policy's share of the
            gap closed (:func:`gap_table`).
        seen: the seeds each model was trained or validated on (:func:`check_seeds` warns).
        trajectories: cell name -> a course its episodes follow instead of its reference
            (a course that no config names, e.g. ``train/outside.py``'s authors' course).
        pool: worker processes (``train.evaluation.flights.worker_pool``) that fly the runs, holding
            the same factories under the same names; None: this process flies them.  The
            results are the same either way.

    Returns:
        ``(results, runs)``: results ``{cell: {summary, compare, gap_closed,
        hover_fraction, wall_s, episodes}}`` (JSON-ready) and the raw :class:`CellRun` per
        cell and policy.
    """
    from tqdm.auto import tqdm

    suite = load_suite(suite) if not isinstance(suite, Suite) else suite
    seeds = check_seeds(seed0, suite.episodes if episodes is None else episodes, seen)
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int)
                              or steps < 1):
        raise ValueError(f"steps = {steps!r}; allowed: an integer >= 1 (or None)")
    for cell in suite.cells:
        cell.groups(seeds)  # equal course groups, before anything is flown
    trajectories = dict(trajectories or {})
    unknown = set(trajectories) - {c.name for c in suite.cells}
    if unknown:
        raise ValueError(f"trajectories for {sorted(unknown)}: not cells of suite "
                         f"{suite.name!r}")
    bar = tqdm(total=len(suite.cells) * len(policies), desc=suite.name, disable=not progress,
               unit="run")
    flown = {}
    if pool is None:
        for cell in suite.cells:
            for name, factory in policies.items():
                bar.set_postfix_str(f"{cell.name}: {name}")
                flown[cell.name, name] = fly_cell(suite, cell, factory, seeds, steps,
                                                  trajectories.get(cell.name))
                bar.update()
    else:
        futures = {pool.submit(fly_run, suite, cell, name, seeds, steps,
                               trajectories.get(cell.name)): (cell.name, name)
                   for cell in suite.cells for name in policies}
        for future in as_completed(futures):
            flown[futures[future]] = future.result()
            bar.set_postfix_str(": ".join(futures[future]))
            bar.update()
    results, runs = {}, {}
    for cell in suite.cells:
        runs[cell.name] = {name: flown[cell.name, name] for name in policies}
        cr = runs[cell.name]
        results[cell.name] = {
            "base": cell.base, "overrides": cell.overrides, "references": cell.references,
            "hover_fraction": worst_hover_fraction(cell.config()), "seeds": [seeds[0], seeds[-1]],
            "summary": {p: metrics.summarise(r.values) for p, r in cr.items()},
            "compare": compare(cr, baselines),
            "gap_closed": gap_table(cr, baselines, references),
            "wall_s": {p: r.wall for p, r in cr.items()},
            "episodes": {p: {k: v.tolist() for k, v in r.values.items()} for p, r in cr.items()},
        }
    bar.close()
    return results, runs


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
