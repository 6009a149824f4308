"""Evaluate policies on suites of scenarios, paired by seed, with intervals.

    python train/evaluate.py                   # the three suites: paper, generalisation, stress
    python train/evaluate.py --scenario paper_robust --policy controller --policy residual

Policies: ``controller`` (``baselines.DistributedWrenchController``), ``integral``
(``baselines.IntegralWrenchController`` with its default gains), ``integral_tuned`` (the gains
of ``configs/baselines/integral_tuned.yaml``, from ``train/tune_integral.py``), ``residual``
(``--model``, default ``models/residual.npz``) and any ``--extra-model NAME=PATH``
(residual policy files, ``.npz`` or SB3 ``.zip``, or ``.pt`` policies of ``train/ippo.py`` and
``train/mappo.py`` through ``train.marl_common.MarlPolicy``) and any ``--rllib NAME=RUN_DIR``
(runs of ``train/rllib_ppo.py``, through ``train.rllib_ppo.RLlibPolicy``; needs the ``rllib``
extra).
The first three are the baselines every other policy is compared with.

The upper row: ``centralised`` (``baselines.CentralisedReference`` with the tuned integral
gains) and ``centralised_pd`` (the same without integral action) are NOT policies of the
environment's no-communication setting: they fuse all robots' measurements and allocate all
4N rotors jointly with the true attachments (``baselines/centralised.py``).  For every other
non-baseline policy the table gives its share of the gap closed per cell and metric,
``(best baseline - policy) / (best baseline - best reference)`` of the means
(``cotransport_env.metrics.gap_closed``; "n/a" where the gap is not positive).

Suites (``configs/suites``, see ``train/suite.py`` for the format and the seed table; by
default all of :data:`DEFAULT_SUITES`): every
policy flies the same K episodes (default 50, seeds 100 000 + k; ``--seed`` any integer >= 0)
in each cell.  Where those seeds overlap what a model was trained, tuned or validated on
(:func:`seen_seeds`), a ``SeenSeedWarning`` says so.  Metrics per episode
(``cotransport_env.metrics``, a crash counted over the rest of the horizon): whole-episode and
steady-state (last half) RMS, max error, settling time to 2 cm, success, effort, fallbacks;
means with 95 % intervals (t for means, Wilson for rates, bootstrap for counts); differences
against each baseline and against the better baseline per metric with a paired 95 % t
interval over every episode.  Everything named is checked (suites, scenarios, policies,
models) before anything is flown.

Writes into ``--out``: ``table.txt`` (printed too), ``results.csv``, ``comparisons.csv``,
``gap_closed.csv``,
``results.json`` (or ``--json``; models recorded as repository-relative path or file name plus
sha256), ``errors_<cell>.png`` (``--plots``) and ``hard_episode.gif`` (``--gif``, off by
default: about 10 s per policy).  ``controller`` and ``integral`` never import torch.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.centralised import CentralisedReference  # noqa: E402
from baselines.integral import IntegralWrenchController  # noqa: E402
from cotransport_env.config import Config, ConfigError, load_config  # noqa: E402
from cotransport_env.control.distributed import DistributedWrenchController  # noqa: E402
from cotransport_env.files import WriteError, write_json, write_text  # noqa: E402
from cotransport_env.metrics import t_interval  # noqa: E402
from train.common import SEED_BLOCK, dataclass_parser, model_seeds  # noqa: E402
from train.report import format_table, jsonable, plot_errors, write_csvs  # noqa: E402
from train.suite import (  # noqa: E402
    SUITE_SEED,
    Suite,
    check_seeds,
    evaluate_suite,
    load_suite,
    scenario_suite,
)
from train.tune_integral import TUNE_SEED, TUNED_PATH, load_gains  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = ROOT / "models" / "residual.npz"
BASELINES = ("controller", "integral", "integral_tuned")
REFERENCES = ("centralised", "centralised_pd")  # the upper row (module docstring)
POLICIES = BASELINES + ("residual",) + REFERENCES
DEFAULT_SUITES = ("paper", "generalisation", "stress")  # the default run: every suite
interval = t_interval  # mean and 95 % Student-t interval (kept for callers)
T = TypeVar("T")


@dataclass
class Args:
    """Command-line arguments."""

    suite: list[str] = field(default_factory=list)  # suite names/paths (default: DEFAULT_SUITES)
    scenario: list[str] = field(default_factory=list)  # scenarios as one ad-hoc suite instead
    policy: list[str] = field(default_factory=list)  # subset of POLICIES (default all)
    method: list[str] = field(default_factory=list)  # alias of --policy
    model: str = str(DEFAULT_MODEL)  # residual policy file (.npz, or an SB3 PPO .zip)
    extra_model: list[str] = field(default_factory=list)  # NAME=PATH: residual .zip, IPPO/MAPPO .pt
    rllib: list[str] = field(default_factory=list)  # train/rllib_ppo.py runs, NAME=RUN_DIR
    episodes: int | None = None  # per cell and policy (default the suite's: 50)
    seed: int = SUITE_SEED  # first episode seed, any integer >= 0
    steps: int | None = None  # control steps per episode (default each cell's max_steps)
    out: str = "outputs/eval"  # folder for the table, CSV, JSON, plots and GIF
    json: str | None = None  # results JSON (default <out>/results.json)
    plots: bool = True  # errors_<cell>.png per cell
    gif: bool = False  # hard_episode.gif: one hard episode per policy, side by side
    progress_bar: bool = True


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse ``argv`` into :class:`Args` (names are checked by :func:`prepare`)."""
    p = dataclass_parser(Args, __doc__.split("\n")[0],
                         {"json": str, "steps": int, "episodes": int})
    return Args(**vars(p.parse_args(argv)))


def portable(path: str | Path) -> str:
    """A path as committed results record it: relative to the repository if inside it, else
    its last component (never a machine's absolute path)."""
    path = Path(path).resolve()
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
                  records: dict[str, dict] | None = None) -> dict[str, object]:
    """Factories ``cfg -> policy`` for the named policies; models are loaded and checked here,
    once, and their :func:`file_record` put in ``records`` at that moment (a residual's is
    the hash of exactly the bytes loaded)."""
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
        elif name == "centralised_pd":
            out[name] = lambda cfg: CentralisedReference.from_config(cfg, integral=False)
        elif str(models[name]).startswith(RLLIB):
            from train.rllib_ppo import RLlibPolicy

            run_dir = models[name][len(RLLIB):]
            RLlibPolicy.load(run_dir)  # checked once, here
            out[name] = lambda cfg, d=run_dir: RLlibPolicy.load(d, cfg)
        elif str(models[name]).endswith(".pt"):
            from train.marl_common import MarlPolicy

            MarlPolicy.load(models[name], load_config("paper_8quad"))  # checked once, here
            out[name] = lambda cfg, p=models[name]: MarlPolicy.load(p, cfg)
        else:
            from baselines.residual import ResidualPolicy

            actor, options, records[name] = load_residual(models[name])
            out[name] = lambda cfg, a=actor, o=options: ResidualPolicy(a, cfg, **o)
        if name in models and name not in records:  # hashed when checked, before flying
            p = models[name]
            records[name] = file_record(rllib_module_file(p) if p.startswith(RLLIB) else p)
    return out


def prepare(args: Args) -> tuple[list[Suite], dict[str, object], dict[str, str], dict]:
    """Check everything named before anything is flown: suites (every cell loaded and
    hover-checked), scenarios, policies, models, episodes, steps and seeds.  Returns the
    suites, the policy factories, the model paths by name and the models' file records."""
    if args.suite and args.scenario:
        raise ValueError("give --suite or --scenario, not both")
    suites = [scenario_suite(args.scenario)] if args.scenario else \
        [load_suite(s) for s in (args.suite or list(DEFAULT_SUITES))]
    for s in suites:
        check_seeds(args.seed, s.episodes if args.episodes is None else args.episodes)
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps {args.steps}; allowed: an integer >= 1")
    models = {"residual": args.model}
    for item in args.extra_model:
        name, sep, path = item.partition("=")
        if not sep or not name or not path or name in POLICIES:
            raise ValueError(f"--extra-model {item!r}: allowed: NAME=PATH with NAME not one of "
                             f"{POLICIES}")
        models[name] = path
    for item in args.rllib:
        name, sep, path = item.partition("=")
        if not sep or not name or not path or name in models or name in POLICIES:
            raise ValueError(f"--rllib {item!r}: allowed: NAME=RUN_DIR with a NAME not used "
                             "by another policy")
        models[name] = RLLIB + path
    names = (args.policy + args.method) or [
        p for p in POLICIES if p not in ("integral_tuned", "centralised") or TUNED_PATH.is_file()]
    names += [n for n in models if n != "residual" and n not in names]
    unknown = [n for n in names if n not in POLICIES and n not in models]
    if unknown:
        raise ValueError(f"unknown policy {unknown}; allowed: {list(POLICIES)} or an "
                         "--extra-model name")
    policies, records = {}, {}
    for n in dict.fromkeys(names):
        policies |= load_model(models[n], lambda n=n: make_policies([n], models, records)) \
            if n in models else make_policies([n], models, records)
    return suites, policies, models, records


def load_model(model: str, load: Callable[[], T]) -> T:
    """``load()`` for the model file (or ``--rllib`` run folder) ``model``: any failure is a
    one-line ``ValueError`` naming it (a message that names it already is kept)."""
    shown = model[len(RLLIB):] if model.startswith(RLLIB) else model
    try:
        return load()
    except Exception as err:  # noqa: BLE001 (torch, SB3, zip and Ray errors share no base)
        text = " ".join(str(err).split())
        if shown not in text:
            text = f"model {shown!r}: {type(err).__name__}: {text}"
        raise ValueError(text) from None


RLLIB = "rllib:"  # marks a --rllib run folder among the models
TUNED = ("integral_tuned", "centralised")  # the policies that fly the tuned integral gains


def seen_seeds(names: list[str], models: dict[str, str]) -> dict[str, dict[str, range]]:
    """``{policy: {use: range}}``: the seeds each named policy's model may have been trained,
    tuned or validated on, for ``train.suite.check_seeds``'s warning.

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
    from train.rllib_ppo import module_dir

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


def main(argv: list[str] | None = None) -> dict:
    """Evaluate every policy on every cell; write table, CSVs, JSON, plots (and GIF).

    Returns ``{cell: {summary, compare, ...}}`` over all suites run."""
    args = parse_args(argv)
    suites, policies, models, records = prepare(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, suite_meta = {}, {}
    for suite in suites:
        res, runs = evaluate_suite(suite, policies, args.episodes, args.seed, args.steps,
                                   BASELINES, args.progress_bar, REFERENCES,
                                   seen_seeds(list(policies), models))
        results.update(res)
        suite_meta[suite.name] = {"cells": list(res),
                                  "episodes": args.episodes or suite.episodes}
        if args.plots:
            for cell, cr in runs.items():
                plot_errors(cell, cr, out / f"errors_{cell}.png")
    text = format_table(results, BASELINES)
    print(text)
    write_text(out / "table.txt", text + "\n")
    write_csvs(results, out)
    used = {n: r for n, r in records.items() if n in policies}
    if "integral_tuned" in policies:
        used["integral_tuned"] = file_record(TUNED_PATH)
    rllib = [n for n in used if str(models.get(n, "")).startswith(RLLIB)]
    meta = {"models": used, "suites": suite_meta,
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


def cli(argv: list[str] | None = None) -> int:
    """:func:`main` with bad input reported as one line and exit status 2."""
    try:
        main(argv)
    except (ConfigError, ValueError, FileNotFoundError, WriteError) as err:
        print(f"evaluate.py: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(cli())
