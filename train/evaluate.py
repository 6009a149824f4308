"""Evaluate policies on suites of scenarios, paired by seed, with intervals.

    python train/evaluate.py --suite paper --suite generalisation
    python train/evaluate.py --scenario paper_robust --policy controller --policy residual

Policies: ``controller`` (``baselines.DistributedWrenchController``), ``integral``
(``baselines.IntegralWrenchController`` with its default gains), ``integral_tuned`` (the gains
of ``configs/baselines/integral_tuned.yaml``, from ``train/tune_integral.py``), ``residual``
(``--model``, default ``models/residual.zip``) and any ``--extra-model NAME=PATH``
(residual zips, or ``.pt`` policies of ``train/ippo.py`` and ``train/mappo.py`` through
``train.marl_common.MarlPolicy``) and any ``--rllib NAME=RUN_DIR`` (runs of
``train/rllib_ppo.py``, through ``train.rllib_ppo.RLlibPolicy``; needs the ``rllib`` extra).
The first three are the baselines every other policy is compared with.

The upper row: ``centralised`` (``baselines.CentralisedReference`` with the tuned integral
gains) and ``centralised_pd`` (the same without integral action) are NOT policies of the
environment's no-communication setting: they fuse all robots' measurements and allocate all
4N rotors jointly with the true attachments (``baselines/centralised.py``).  For every other
non-baseline policy the table gives its share of the gap closed per cell and metric,
``(best baseline - policy) / (best baseline - best reference)`` of the means
(``cotransport_env.metrics.gap_closed``; "n/a" where the gap is not positive).

Suites (``configs/suites``, see ``train/suite.py`` for the format and the seed table): every
policy flies the same K episodes (default 50, seeds 100 000 + k) in each cell.  Metrics per
episode (``cotransport_env.metrics``): whole-episode and steady-state (last half) RMS, max
error, settling time to 2 cm, success, effort, fallbacks; means with 95 % intervals (t for
means, Wilson for rates, bootstrap for counts); differences against each baseline and against
the better baseline per metric with a paired 95 % t interval.  Everything named is checked
(suites, scenarios, policies, models) before anything is flown.

Writes into ``--out``: ``table.txt`` (printed too), ``results.csv``, ``comparisons.csv``,
``gap_closed.csv``,
``results.json`` (or ``--json``; models recorded as repository-relative path or file name plus
sha256), ``errors_<cell>.png`` (``--plots``) and ``hard_episode.gif`` (``--gif``, off by
default: about 10 s per policy).  ``controller`` and ``integral`` never import torch.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.centralised import CentralisedReference  # noqa: E402
from baselines.integral import IntegralWrenchController  # noqa: E402
from cotransport_env.config import Config, ConfigError, load_config  # noqa: E402
from cotransport_env.control.distributed import DistributedWrenchController  # noqa: E402
from cotransport_env.metrics import t_interval  # noqa: E402
from train.common import dataclass_parser  # noqa: E402
from train.suite import (  # noqa: E402
    SUITE_SEED,
    CellRun,
    Suite,
    check_seeds,
    evaluate_suite,
    load_suite,
    scenario_suite,
)
from train.tune_integral import TUNED_PATH, load_gains  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = ROOT / "models" / "residual.zip"
BASELINES = ("controller", "integral", "integral_tuned")
REFERENCES = ("centralised", "centralised_pd")  # the upper row (module docstring)
POLICIES = BASELINES + ("residual",) + REFERENCES
interval = t_interval  # mean and 95 % Student-t interval (kept for callers)


@dataclass
class Args:
    """Command-line arguments."""

    suite: list[str] = field(default_factory=list)  # suite names/paths (default: paper)
    scenario: list[str] = field(default_factory=list)  # scenarios as one ad-hoc suite instead
    policy: list[str] = field(default_factory=list)  # subset of POLICIES (default all)
    method: list[str] = field(default_factory=list)  # alias of --policy
    model: str = str(DEFAULT_MODEL)  # SB3 PPO zip of the residual policy
    extra_model: list[str] = field(default_factory=list)  # NAME=PATH: residual .zip, IPPO/MAPPO .pt
    rllib: list[str] = field(default_factory=list)  # train/rllib_ppo.py runs, NAME=RUN_DIR
    episodes: int | None = None  # per cell and policy (default the suite's: 50)
    seed: int = SUITE_SEED  # first episode seed (suite seeds stay below 900 000)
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


def load_residual_actor(path: str | Path) -> object:
    """The actor of a residual PPO zip, checked to be one (54 features in, 4 actions out)."""
    return load_residual(path)[0]


def load_residual(path: str | Path) -> tuple[object, dict]:
    """The actor of a residual PPO zip (checked as in :func:`load_residual_actor`) and the
    ``ResidualPolicy`` options it records (``baselines.residual.policy_options``)."""
    from baselines.residual import FEATURE_DIM, policy_actor, policy_options

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"model {str(path)!r}: no such file")
    from stable_baselines3 import PPO

    try:
        model = PPO.load(str(p), device="cpu")
    except Exception as err:  # noqa: BLE001 (any failure means: not a usable zip)
        raise ValueError(f"model {str(path)!r}: not a loadable SB3 PPO zip "
                         f"({type(err).__name__}: {err})") from None
    obs, act = model.observation_space.shape, model.action_space.shape
    if obs != (FEATURE_DIM,) or act != (4,):
        raise ValueError(f"model {str(path)!r} takes observations {obs} and gives actions "
                         f"{act}; a residual policy takes ({FEATURE_DIM},) features and gives "
                         "(4,) actions (is it a model of another task?)")
    try:
        options = policy_options(getattr(model, "residual_base", None))
    except ValueError as err:
        raise ValueError(f"model {str(path)!r}: {err}") from None
    return policy_actor(model.policy), options


def make_policies(names: list[str], models: dict[str, str]) -> dict[str, object]:
    """Factories ``cfg -> policy`` for the named policies; residual models are loaded and
    checked here, once."""
    out = {}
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

            actor, options = load_residual(models[name])
            out[name] = lambda cfg, a=actor, o=options: ResidualPolicy(a, cfg, **o)
    return out


def prepare(args: Args) -> tuple[list[Suite], dict[str, object], dict[str, str]]:
    """Check everything named before anything is flown: suites (every cell loaded and
    hover-checked), scenarios, policies, models, episodes, steps and seeds."""
    if args.suite and args.scenario:
        raise ValueError("give --suite or --scenario, not both")
    suites = [scenario_suite(args.scenario)] if args.scenario else \
        [load_suite(s) for s in (args.suite or ["paper"])]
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
    return suites, make_policies(list(dict.fromkeys(names)), models), models


RLLIB = "rllib:"  # marks a --rllib run folder among the models


def rllib_module_file(model: str) -> Path:
    """The weights file of the shared module of a ``--rllib`` run (what results record)."""
    from train.rllib_ppo import module_dir

    return module_dir(model[len(RLLIB):]) / "module_state.pkl"


UNITS = {"rms_pos": 1e3, "ss_rms_pos": 1e3, "max_pos": 1e3}  # m -> mm in the table


def _ci(s: dict, scale: float = 1.0, sign: str = "") -> str:
    """``mean [lo, hi]`` to 3 digits; the mean alone when the interval has no width."""
    m, lo, hi = (scale * s[k] for k in ("mean", "lo", "hi"))
    if not math.isfinite(m):
        return "n/a"
    if f"{lo:.3g}" == f"{hi:.3g}" == f"{m:.3g}":
        return f"{m:{sign}.3g}"
    return f"{m:{sign}.3g} [{lo:{sign}.3g}, {hi:{sign}.3g}]"


LEGEND = ("Indented rows: policy - baseline in mm, mean [paired 95 % t interval] of the "
          "whole-episode (rms)\nand steady-state (ss, last half) RMS; 'best' is the better "
          "baseline per metric (named).\nsettle s: median time to stay within 2 cm ('never': "
          "half or more never do); fallbacks: mean robot-steps.\n'gap closed': (best "
          "baseline - policy) / (best baseline - best centralised row (named)) of the means, "
          "'of' the gap\nin mm (n/a: no gap); the centralised rows fuse all robots' "
          "measurements and know the true attachments:\nnot policies of the setting, and "
          "limits of information at the baselines' gains, not of control.")


def format_table(results: dict) -> str:
    """Mean [95 % interval] per cell and policy, then the paired differences (< 120 chars)."""
    head = (f"{'cell':<13} {'policy':<15} {'rms_pos mm':>20} {'ss_rms_pos mm':>20} "
            f"{'max_pos mm':>10} {'settle s':>8} {'success':>8} {'fallbacks':>9}")
    lines = [head, "-" * len(head)]
    for cell, res in results.items():
        for pol, s in res["summary"].items():
            settle = s["settle_time"]["median"]
            settle = f"{settle:.3g}" if math.isfinite(settle) else "never"
            lines.append(
                f"{cell:<13.13} {pol:<15.15} {_ci(s['rms_pos'], 1e3):>20} "
                f"{_ci(s['ss_rms_pos'], 1e3):>20} {1e3 * s['max_pos']['mean']:>10.3g} "
                f"{settle:>8} {100 * s['success']['mean']:>7.0f}% "
                f"{s['fallbacks']['mean']:>9.3g}")
        for pair, c in res["compare"].items():
            pol, _, base = pair.partition(" - ")
            if base != "best" and not (pol in BASELINES and base == "controller"):
                continue
            parts = [f"{label} {_ci(c[m], 1e3, '+')}" + (f" ({c[m]['baseline']})"
                                                         if base == "best" else "")
                     for label, m in (("rms", "rms_pos"), ("ss", "ss_rms_pos"))]
            lines.append(f"  {pair:<27} " + ", ".join(parts))
        for pol, g in res.get("gap_closed", {}).items():
            parts = [f"{label} {_share(g[m])} ({g[m]['reference']})"
                     for label, m in (("rms", "rms_pos"), ("ss", "ss_rms_pos"))]
            lines.append(f"  {pol + ' gap closed':<27} " + ", ".join(parts))
    return "\n".join(lines + [LEGEND])


def _share(g: dict) -> str:
    """A share of the gap closed as a percentage of the gap in mm, "n/a" where not defined."""
    gap = 1e3 * (g["baseline_mean"] - g["reference_mean"])
    x = g["share"]
    if x is None or not math.isfinite(x):
        return f"n/a (gap {gap:.3g} mm)"
    return f"{100 * x:.0f} % of {gap:.3g} mm"


def write_csvs(results: dict, out: Path) -> None:
    """``results.csv`` (cell, policy, metric: mean, interval), ``comparisons.csv`` and
    ``gap_closed.csv`` (share of the gap closed per cell, policy and metric)."""
    with (out / "results.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cell", "policy", "metric", "mean", "ci95_lo", "ci95_hi"])
        for cell, res in results.items():
            for pol, s in res["summary"].items():
                for metric, v in s.items():
                    w.writerow([cell, pol, metric, v["mean"], v["lo"], v["hi"]])
    with (out / "comparisons.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cell", "policy", "baseline", "metric", "mean_difference", "ci95_lo",
                    "ci95_hi", "pairs", "relative_change"])
        for cell, res in results.items():
            for pair, c in res["compare"].items():
                pol, _, base = pair.partition(" - ")
                for metric, v in c.items():
                    w.writerow([cell, pol, v.get("baseline", base), metric, v["mean"], v["lo"],
                                v["hi"], v["n"], v["relative"]])
    with (out / "gap_closed.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cell", "policy", "metric", "share", "mean", "baseline", "baseline_mean",
                    "reference", "reference_mean"])
        for cell, res in results.items():
            for pol, g in res.get("gap_closed", {}).items():
                for metric, v in g.items():
                    w.writerow([cell, pol, metric, v["share"], v["mean"], v["baseline"],
                                v["baseline_mean"], v["reference"], v["reference_mean"]])


def _jsonable(x: object) -> object:
    """Non-finite floats -> None (strict JSON); numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def plot_errors(cell: str, runs: dict[str, CellRun], path: Path) -> None:
    """Mean (line) and 25-75 % band of |e_p| and |e_R| vs time, policies overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for pol, r in runs.items():
        for ax, e in zip(axes, (r.pos_error, r.att_error), strict=True):
            line, = ax.plot(r.time, np.nanmean(e, 0), lw=1.2, label=pol)
            lo, hi = np.nanpercentile(e, [25, 75], axis=0)
            ax.fill_between(r.time, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    axes[0].set_ylabel("position error |e_p| (m)")
    axes[1].set_ylabel("attitude error |e_R|")
    axes[1].set_xlabel("time (s)")
    k = len(next(iter(runs.values())).pos_error)
    axes[0].set_title(f"{cell}: mean over {k} episodes (band: 25-75 %)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def hard_gif(cfg: Config, policies: dict[str, object], seed: int, path: Path,
             every: int = 25, steps: int | None = None) -> int:
    """One episode (seed ``seed``) per policy, rendered side by side into a GIF; returns the
    number of frames.  Prints what it does (rendering takes about 10 s per policy)."""
    import imageio.v2 as imageio

    from cotransport_env.envs.render import render_flight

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
    suites, policies, models = prepare(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, suite_meta = {}, {}
    for suite in suites:
        res, runs = evaluate_suite(suite, policies, args.episodes, args.seed, args.steps,
                                   BASELINES, args.progress_bar, REFERENCES)
        results.update(res)
        suite_meta[suite.name] = {"cells": list(res),
                                  "episodes": args.episodes or suite.episodes}
        if args.plots:
            for cell, cr in runs.items():
                plot_errors(cell, cr, out / f"errors_{cell}.png")
    text = format_table(results)
    print(text)
    (out / "table.txt").write_text(text + "\n")
    write_csvs(results, out)
    used = {n: file_record(p) if not p.startswith(RLLIB) else file_record(rllib_module_file(p))
            for n, p in models.items() if n in policies}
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
    Path(args.json or out / "results.json").write_text(
        json.dumps(_jsonable(meta | {"results": results}), indent=1))
    if args.gif:
        hard_gif(load_config("hard"), policies, args.seed, out / "hard_episode.gif",
                 steps=args.steps)
    return results


def cli(argv: list[str] | None = None) -> int:
    """:func:`main` with bad input reported as one line and exit status 2."""
    try:
        main(argv)
    except (ConfigError, ValueError, FileNotFoundError) as err:
        print(f"evaluate.py: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(cli())
