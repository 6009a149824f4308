"""The evaluation of ``train/evaluate.py`` (what it flies, scores and writes is described there).

Imported only after the options are parsed, so that ``--help`` and bad options answer without
loading the numerical core.
"""


from __future__ import annotations

import dataclasses
import hashlib
import re
import tempfile
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import TypeVar

import numpy as np

from baselines.centralised import CentralisedReference
from baselines.integral import IntegralWrenchController
from baselines.observer import ObserverWrenchController
from cotransport_env.config import Config, load_config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.files import WriteError, write_json, write_text
from cotransport_env.package_data import data_relative
from train.common import SEED_BLOCK, model_seeds, parse_overrides
from train.evaluation.flights import resolve_jobs, running, worker_pool
from train.evaluation.options import BASELINES, DEFAULT_SUITES, POLICIES, REFERENCES, ROOT, Args
from train.evaluation.report import format_table, jsonable, plot_errors, write_csvs
from train.evaluation.scoring import evaluate_suite
from train.evaluation.suite import Suite, check_flyable, check_seeds, load_suite, scenario_suite
from train.tune_integral import TUNE_SEED, TUNED_PATH, load_gains
from train.tune_observer import OBSERVER_PATH, load_observer_base

T = TypeVar("T")


def portable(path: str | Path) -> str:
    """A path as committed results record it: a shipped file relative to the package's data
    folder (``models/residual_stress.npz``, the same from a clone and from a wheel), else
    relative to the repository if inside it, else its last component (never a machine's
    absolute path)."""
    path = Path(path).resolve()
    shipped = data_relative(path)
    if shipped is not None:
        return shipped
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return path.name


def file_record(path: str | Path) -> dict:
    """How a committed result names a file: :func:`portable` path plus its sha256."""
    return {"path": portable(path), "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()}


def load_residual(path: str | Path) -> tuple[object, dict, dict]:
    """The actor of a residual policy file (``.npz``, or an SB3 zip read without unpickling;
    checked: 54 features in, 4 actions out), the ``ResidualPolicy`` options it records, and
    the file's record (:func:`file_record` of exactly the bytes that were loaded)."""
    from baselines.model_file import ModelBytes
    from baselines.residual import load_actor_and_options

    model = ModelBytes.read(path)
    actor, options = load_actor_and_options(model)
    return actor, options, {"path": portable(path), "sha256": model.sha256}


def make_policies(names: list[str], models: dict[str, str],
                  records: dict[str, dict] | None = None,
                  loaded: dict[str, tuple] | None = None) -> dict[str, object]:
    """Factories ``cfg -> policy`` for the named policies; models are loaded and checked here,
    once, and their :func:`file_record` put in ``records`` at that moment (a residual's is
    the hash of exactly the bytes loaded).

    ``loaded``: residual actors already read, ``{name: (actor, options, record)}``
    (:func:`load_residual`), used instead of reading the file again; residuals read here are
    added to it: the evaluation's worker processes reuse the parent's actors.  An SB3 zip is
    read to the same NumPy actor as its ``.npz``, without torch or ``PPO.load``
    (``baselines.zip_actor.read_zip_actor``), so the two fly alike (issue 29 item 5)."""
    out: dict[str, object] = {}
    records = {} if records is None else records
    for name in names:
        if name == "controller":
            out[name] = DistributedWrenchController.from_config
        elif name == "integral":
            out[name] = IntegralWrenchController.from_config
        elif name == "integral_tuned":
            gains = load_gains(TUNED_PATH)
            out[name] = lambda cfg, g=gains: IntegralWrenchController.from_config(cfg, g)
        elif name == "centralised":
            gains = load_gains(TUNED_PATH)
            out[name] = lambda cfg, g=gains: CentralisedReference.from_config(cfg, g)
        elif name in ("observer", "centralised_observer"):
            base = load_observer_base(OBSERVER_PATH)
            build = ObserverWrenchController.from_config if name == "observer" else \
                CentralisedReference.from_config
            out[name] = lambda cfg, g=base.integral, o=base.observer, b=build: \
                b(cfg, g, observer=o)
        elif name == "centralised_pd":
            out[name] = lambda cfg: CentralisedReference.from_config(cfg, integral=False)
        elif str(models[name]).startswith(RLLIB):
            from train.rllib.run import RLlibPolicy

            run_dir = models[name][len(RLLIB):]
            RLlibPolicy.load(run_dir)  # checked once, here
            out[name] = lambda cfg, d=run_dir: RLlibPolicy.load(d, cfg)
        elif str(models[name]).endswith(".pt"):
            from train.marl.policy import MarlPolicy

            MarlPolicy.load(models[name], load_config("paper_8quad"))  # checked once, here
            out[name] = lambda cfg, p=models[name]: MarlPolicy.load(p, cfg)
        else:
            from baselines.residual import ResidualPolicy

            if loaded is not None and name in loaded:
                actor, options, records[name] = loaded[name]
            else:
                actor, options, records[name] = load_residual(models[name])
                if loaded is not None:
                    loaded[name] = (actor, options, records[name])
            out[name] = lambda cfg, a=actor, o=options: ResidualPolicy(a, cfg, **o)
        if name in models and name not in records:  # hashed when checked, before flying
            p = models[name]
            records[name] = file_record(rllib_module_file(p) if p.startswith(RLLIB) else p)
    return out


def prepare(args: Args, loaded: dict[str, tuple] | None = None,
            ) -> tuple[list[Suite], dict[str, object], dict[str, str], dict]:
    """Check everything named before anything is flown: suites (every cell loaded and
    hover-checked), scenarios, policies, models, episodes, steps and seeds.  Returns the
    suites, the policy factories, the model paths by name and the models' file records."""
    if args.suite and args.scenario:
        raise ValueError("give --suite or --scenario, not both")
    suites = [scenario_suite(args.scenario)] if args.scenario else \
        [load_suite(s) for s in (args.suite or list(DEFAULT_SUITES))]
    suites = [with_overrides(s, parse_overrides(args.override)) for s in suites]
    for s in suites:
        check_seeds(args.seed, s.episodes if args.episodes is None else args.episodes)
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps {args.steps}; allowed: an integer >= 1")
    if args.jobs < 0:
        raise ValueError(f"--jobs {args.jobs}; allowed: an integer >= 0 (0: auto)")
    models = {"residual": args.model}
    for item in args.extra_model:
        name, sep, path = item.partition("=")
        if not sep or not name or not path or name in POLICIES:
            raise ValueError(f"--extra-model {item!r}: allowed: NAME=PATH with NAME not one of "
                             f"{POLICIES}")
        if name in models:
            raise ValueError(f"--extra-model {item!r}: the name {name!r} is given twice (also "
                             f"{name}={models[name]}); allowed: a different NAME per model")
        models[name] = path
    for item in args.rllib:
        name, sep, path = item.partition("=")
        if not sep or not name or not path or name in models or name in POLICIES:
            raise ValueError(f"--rllib {item!r}: allowed: NAME=RUN_DIR with a NAME not used "
                             "by another policy")
        models[name] = RLLIB + path
    names = (args.policy + args.method) or [
        p for p in POLICIES if (p not in TUNED or TUNED_PATH.is_file())
        and (p not in OBSERVED or OBSERVER_PATH.is_file())]
    names += [n for n in models if n != "residual" and n not in names]
    unknown = [n for n in names if n not in POLICIES and n not in models]
    if unknown:
        raise ValueError(f"unknown policy {unknown}; allowed: {list(POLICIES)} or an "
                         "--extra-model name")
    policies, records = {}, {}
    for n in dict.fromkeys(names):
        policies |= load_model(models[n], lambda n=n: make_policies([n], models, records,
                                                                    loaded)) \
            if n in models else make_policies([n], models, records)
    return suites, policies, models, records


def policy_factories(args: Args, loaded: dict[str, tuple] | None = None) -> dict[str, object]:
    """The policy factories of :func:`prepare` alone (what each worker process builds, from
    the residual actors the parent ``loaded``)."""
    return prepare(args, loaded)[1]


def evaluation_work(args: Args, suites: list[Suite], policies: int) -> int:
    """Episode-steps the evaluation flies, summed over every run (``train.evaluation.flights``)."""
    return policies * sum((args.episodes or s.episodes)
                          * (args.steps or c.config().sim.max_steps)
                          for s in suites for c in s.cells)


def with_overrides(suite: Suite, overrides: dict) -> Suite:
    """``suite`` with ``overrides`` (``--override``, parsed) added to every cell's own, each
    cell checked again (a bad key or value: ``ConfigError`` naming the cell)."""
    if not overrides:
        return suite
    cells = tuple(dataclasses.replace(c, overrides=c.overrides | overrides) for c in suite.cells)
    for cell in cells:
        check_flyable(cell.config(), cell.name)
    return dataclasses.replace(suite, cells=cells)


def load_model(model: str, load: Callable[[], T]) -> T:
    """``load()`` for the model file (or ``--rllib`` run folder) ``model``: any failure is a
    one-line ``ValueError`` naming it (a message that names it already is kept)."""
    shown = model[len(RLLIB):] if model.startswith(RLLIB) else model
    try:
        return load()
    except Exception as err:
        text = " ".join(str(err).split())
        if shown not in text:
            text = f"model {shown!r}: {type(err).__name__}: {text}"
        raise ValueError(text) from None


RLLIB = "rllib:"  # marks a --rllib run folder among the models
TUNED = ("integral_tuned", "centralised", "observer", "centralised_observer")
"""The policies that fly the tuned integral gains."""
OBSERVED = ("observer", "centralised_observer")
"""The policies that fly the tuned observer (``train/tune_observer.py``)."""


def seen_seeds(names: list[str], models: dict[str, str]) -> dict[str, dict[str, range]]:
    """``{policy: {use: range}}``: the seeds each named policy's model may have been trained,
    tuned or validated on, for ``train.evaluation.suite.check_seeds``'s warning.

    Residual zips and ``.pt`` policies: ``train.common.model_seeds`` (the ``args.json``
    recorded with the model; without one, every seed from 900 000 on).  The tuned gains
    (:data:`TUNED`): ``tune_integral.py`` flies ``TUNE_SEED + k``, inside run seed 0's training
    block.  ``--rllib`` runs are not checked (RLlib seeds its env runners itself); the plain
    controller and the default-gain integral have seen nothing."""
    seen = {}
    for name in names:
        path = models.get(name)
        if name in TUNED:
            seen[name] = {"tuning": range(TUNE_SEED, TUNE_SEED + SEED_BLOCK)}
        elif path is not None and not str(path).startswith(RLLIB):
            seen[name] = model_seeds(path)
    return seen


def rllib_module_file(model: str) -> Path:
    """The weights file of the shared module of a ``--rllib`` run (what results record)."""
    from train.rllib.run import module_dir

    return module_dir(model[len(RLLIB):]) / "module_state.pkl"


def hard_gif(cfg: Config, policies: dict[str, object], seed: int, path: Path,
             every: int = 25, steps: int | None = None) -> int:
    """One episode (seed ``seed``) per policy, rendered side by side into a GIF; returns the
    number of frames.  Prints what it does (rendering takes about 10 s per policy)."""
    import imageio.v2 as imageio

    from cotransport_env.rollout import render_flight

    panels = []
    for name, factory in policies.items():
        print(f"rendering {name} for {path.name} ...", flush=True)
        panels.append(render_flight(cfg, factory(cfg), seed, every, steps, title=name))
    n = min(len(p) for p in panels)
    frames = [np.concatenate([p[i] for p in panels], axis=1) for i in range(n)]
    imageio.mimsave(path, frames, duration=1000.0 * every * cfg.sim.control_dt / 2, loop=0)
    print(f"wrote {path} ({n} frames)")
    return n


def plot_name(cell: str, taken: set[str]) -> str:
    """``errors_<name>.png`` for ``cell``, added to ``taken``: the scenario's name (a path's
    stem), anything but letters, digits, ``-``, ``_`` and ``.`` replaced by ``_`` so that the
    plot lands inside ``--out`` (``--scenario ../../x.yaml`` once wrote outside it), and a
    number added to a name already taken."""
    stem = Path(cell).stem if Path(cell).suffix in (".yaml", ".yml") else cell
    name = re.sub(r"[^\w.-]", "_", stem).lstrip(".") or "cell"
    unique, k = name, 1
    while unique in taken:
        k += 1
        unique = f"{name}_{k}"
    taken.add(unique)
    return f"errors_{unique}.png"


RESULT_FILES = ("table.txt", "results.csv", "comparisons.csv", "gap_closed.csv", "results.json",
                "hard_episode.gif", "errors_*.png")  # what evaluate writes into --out


def results_folder(args: Args) -> Path:
    """``--out``, created: a folder holding no earlier results (:data:`RESULT_FILES`, and
    ``--json``) unless ``--overwrite`` (a ``ValueError`` listing them), and one that can be
    written (a ``WriteError`` otherwise)."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; allowed: a folder")
    earlier = sorted(str(p) for n in RESULT_FILES for p in out.glob(n)) if out.is_dir() else []
    if args.json and Path(args.json).exists():
        earlier.append(args.json)
    if earlier and not args.overwrite:
        raise ValueError(f"--out {out} holds the results of an earlier evaluation "
                         f"({', '.join(earlier)}); allowed: a new folder, or --overwrite to "
                         f"replace them")
    try:
        out.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out).close()
    except OSError as err:
        raise WriteError(err.errno, err.strerror, str(out)) from None
    return out


def evaluate(args: Args) -> dict:
    """Evaluate every policy on every cell; write table, CSVs, JSON, plots (and GIF).

    Returns ``{cell: {summary, compare, ...}}`` over all suites run."""
    loaded: dict[str, tuple] = {}
    suites, policies, models, records = prepare(args, loaded)
    out = results_folder(args)
    results, suite_meta, plotted = {}, {}, set()
    jobs = resolve_jobs(args.jobs, evaluation_work(args, suites, len(policies)),
                        sum(len(s.cells) for s in suites) * len(policies))
    with ExitStack() as stack:
        pool = stack.enter_context(running(worker_pool(
            jobs, partial(policy_factories, args, loaded)))) \
            if jobs > 1 else None
        for suite in suites:
            res, runs = evaluate_suite(suite, policies, args.episodes, args.seed, args.steps,
                                       BASELINES, args.progress_bar, REFERENCES,
                                       seen_seeds(list(policies), models), pool=pool)
            results.update(res)
            suite_meta[suite.name] = {"cells": list(res),
                                      "episodes": args.episodes or suite.episodes}
            if args.plots:
                for cell, cr in runs.items():
                    plot_errors(cell, cr, out / plot_name(cell, plotted))
    text = format_table(results, BASELINES)
    print(text)
    write_text(out / "table.txt", text + "\n")
    write_csvs(results, out)
    used = {n: r for n, r in records.items() if n in policies}
    if "integral_tuned" in policies:
        used["integral_tuned"] = file_record(TUNED_PATH)
    if "observer" in policies:
        used["observer"] = file_record(OBSERVER_PATH)
    rllib = [n for n in used if str(models.get(n, "")).startswith(RLLIB)]
    meta = {"models": used, "suites": suite_meta, "jobs": jobs,
            "args": asdict(args) | {"model": used.get("residual", {}).get("path"),
                                    "out": portable(out),
                                    "json": args.json and portable(args.json),
                                    "extra_model": [f"{n}={used[n]['path']}" for n in used
                                                    if n not in POLICIES and n not in rllib],
                                    "rllib": [f"{n}={used[n]['path']}" for n in rllib]}}
    write_json(Path(args.json or out / "results.json"), jsonable(meta | {"results": results}))
    if args.gif:
        hard_gif(load_config("hard"), policies, args.seed, out / "hard_episode.gif",
                 steps=args.steps)
    return results


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
