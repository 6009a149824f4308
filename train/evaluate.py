"""Controller alone vs controller + learned residual vs integral baseline, on held-out seeds.

    python train/evaluate.py --model models/residual_hard.zip --episodes 20 --seed 0

For each scenario and method, ``K`` episodes with seeds ``S, S+1, ...`` (never used in
training: see the seed table of ``train.common``).  Metrics per episode (``EpisodeStats``):
RMS and max position error (m), RMS attitude error, success (no termination), control effort
(RMS thrust minus hover, N), allocation fallbacks (robot-steps); each reported as the mean with
a 95% Student-t confidence interval over episodes.  Writes ``results.csv``, the ``--json`` file,
``errors_<scenario>.png`` (mean error vs time, all methods overlaid, as the paper's Fig. 9/11)
and ``hard_episode.gif`` (one hard episode per method, side by side) into ``--out``.  The
``controller`` and ``integral`` methods never import torch.
"""

from __future__ import annotations

import csv
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.integral import IntegralWrenchController  # noqa: E402
from cotransport_env.config import Config, load_config, with_overrides  # noqa: E402
from cotransport_env.control.distributed import DistributedWrenchController  # noqa: E402
from train.common import EpisodeStats, dataclass_parser, run_episodes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODEL = ROOT / "models" / "residual_hard.zip"
METHODS = ("controller", "residual", "integral")


@dataclass
class Args:
    """Command-line arguments."""

    model: str = str(DEFAULT_MODEL)  # SB3 PPO zip of a residual policy
    scenario: list[str] = field(default_factory=list)  # default paper_8quad, paper_robust, hard
    episodes: int = 20  # K episodes per scenario and method
    seed: int = 0  # first evaluation seed
    json: str | None = None  # results JSON (default <out>/results.json)
    out: str = "outputs/eval"  # folder for CSV, plots and GIF
    method: list[str] = field(default_factory=list)  # subset of METHODS (default all)
    steps: int | None = None  # control steps per episode (default the scenario's max_steps)
    gif: bool = True  # write the hard-episode GIF
    plots: bool = True


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse ``argv`` into :class:`Args`."""
    p = dataclass_parser(Args, __doc__.split("\n")[0], {"json": str, "steps": int})
    args = Args(**vars(p.parse_args(argv)))
    args.scenario = args.scenario or ["paper_8quad", "paper_robust", "hard"]
    args.method = args.method or list(METHODS)
    unknown = set(args.method) - set(METHODS)
    if unknown:
        p.error(f"unknown method(s) {sorted(unknown)}; choose from {METHODS}")
    return args


def make_policy(method: str, cfg: Config, actor: object | None) -> object:
    """The policy of ``method`` for scenario ``cfg`` (the residual reuses ``actor``)."""
    if method == "controller":
        return DistributedWrenchController.from_config(cfg)
    if method == "integral":
        return IntegralWrenchController.from_config(cfg)
    from baselines.residual import ResidualPolicy

    return ResidualPolicy(actor, cfg)


def interval(x: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95% Student-t confidence interval ``(mean, lo, hi)`` of samples ``x``."""
    from scipy.stats import t

    x = np.asarray(x, float)
    m = float(np.mean(x))
    if len(x) < 2:
        return m, m, m
    h = float(t.ppf(0.975, len(x) - 1) * np.std(x, ddof=1) / np.sqrt(len(x)))
    return m, m - h, m + h


def summarise(stats: EpisodeStats) -> dict[str, dict[str, float]]:
    """``{metric: {mean, lo, hi}}`` of one method on one scenario."""
    return {k: dict(zip(("mean", "lo", "hi"), interval(getattr(stats, k)), strict=True))
            for k in EpisodeStats.METRICS}


def compare(summary: dict[str, dict]) -> dict[str, float | bool]:
    """Relative change of RMS position error vs the controller alone, and whether the 95%
    intervals are apart, for every other method."""
    base = summary["controller"]["rms_pos"]
    out: dict[str, float | bool] = {}
    for method, s in summary.items():
        if method == "controller":
            continue
        r = s["rms_pos"]
        out[f"{method}_change"] = r["mean"] / base["mean"] - 1.0
        out[f"{method}_apart"] = bool(r["hi"] < base["lo"] or r["lo"] > base["hi"])
    return out


def print_table(results: dict) -> str:
    """The results as a text table (mean [95% CI]); also printed."""
    cols = ("rms_pos", "max_pos", "rms_att", "success", "effort", "fallbacks")
    head = f"{'scenario':<13}{'method':<11}" + "".join(f"{c:>29}" for c in cols)
    lines = [head, "-" * len(head)]
    for scen, res in results.items():
        for method, s in res["summary"].items():
            cells = "".join(f"{_fmt(s[c]):>29}" for c in cols)
            lines.append(f"{scen:<13}{method:<11}{cells}")
        lines.append("  vs controller: " + ", ".join(
            f"{k} {v:+.1%}" if isinstance(v, float) else f"{k} {v}"
            for k, v in res["compare"].items()))
    text = "\n".join(lines)
    print(text)
    return text


def _fmt(s: dict) -> str:
    return f" {s['mean']:.3g} [{s['lo']:.3g}, {s['hi']:.3g}]"


def write_csv(results: dict, path: Path) -> None:
    """One row per scenario, method and metric: mean, lo, hi."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scenario", "method", "metric", "mean", "ci95_lo", "ci95_hi"])
        for scen, res in results.items():
            for method, s in res["summary"].items():
                for metric, v in s.items():
                    w.writerow([scen, method, metric, v["mean"], v["lo"], v["hi"]])


def plot_errors(scen: str, stats: dict[str, EpisodeStats], path: Path) -> None:
    """Mean (line) and 25-75 % band of |e_p| and |e_R| vs time, methods overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for method, st in stats.items():
        for ax, e in zip(axes, (st.pos_error, st.att_error), strict=True):
            line, = ax.plot(st.time, np.nanmean(e, 0), lw=1.2, label=method)
            lo, hi = np.nanpercentile(e, [25, 75], axis=0)
            ax.fill_between(st.time, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    axes[0].set_ylabel("position error |e_p| (m)")
    axes[1].set_ylabel("attitude error |e_R|")
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(f"{scen}: mean over {len(next(iter(stats.values())).rms_pos)} episodes "
                      "(band: 25-75 %)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def hard_gif(cfg: Config, policies: dict[str, object], seed: int, path: Path,
             every: int = 25, steps: int | None = None) -> None:
    """One episode (seed ``seed``) per method, rendered side by side into a GIF."""
    import imageio.v2 as imageio

    from cotransport_env.control.policy import thrust_to_action
    from cotransport_env.envs.render import TransportRenderer
    from cotransport_env.envs.task import TransportTask

    cfg = with_overrides(cfg, action_mode="thrust")
    panels = []
    for method, pol in policies.items():
        task = TransportTask(cfg, 1)
        obs = task.reset([np.random.default_rng(seed)])
        if hasattr(pol, "reset"):
            pol.reset()
        ren, trail, frames = TransportRenderer(task.sim, size=(360, 360)), [], []
        ren.fig.suptitle(method)
        for t in range(steps or cfg.sim.max_steps):
            res = task.step(thrust_to_action(pol.thrusts_and_fallback(obs)[0],
                                             cfg.quadrotor.f_max))
            obs = res.obs
            trail.append(task.sim.state.position[0].copy())
            if t % every == 0:
                frames.append(ren.draw(np.asarray(trail)))
            if res.terminated[0]:
                break
        ren.close()
        panels.append(frames)
    n = min(len(p) for p in panels)
    frames = [np.concatenate([p[i] for p in panels], axis=1) for i in range(n)]
    imageio.mimsave(path, frames, duration=1000.0 * every * cfg.sim.control_dt / 2, loop=0)


def main(argv: list[str] | None = None) -> dict:
    """Evaluate every method on every scenario; write table, CSV, JSON, plots and GIF."""
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    actor = None
    if "residual" in args.method:
        from baselines.residual import load_actor

        actor = load_actor(args.model)
    seeds = list(range(args.seed, args.seed + args.episodes))
    results, stats_all = {}, {}
    for scen in args.scenario:
        cfg = load_config(scen)
        stats = {m: run_episodes(cfg, make_policy(m, cfg, actor), seeds, args.steps)
                 for m in args.method}
        summary = {m: summarise(s) for m, s in stats.items()}
        results[scen] = {"summary": summary, "seeds": seeds,
                         "compare": compare(summary) if "controller" in summary else {},
                         "episodes": {m: {k: getattr(s, k).tolist()
                                          for k in EpisodeStats.METRICS}
                                      for m, s in stats.items()}}
        stats_all[scen] = stats
        if args.plots:
            plot_errors(scen, stats, out / f"errors_{scen}.png")
    (out / "table.txt").write_text(print_table(results) + "\n")
    write_csv(results, out / "results.csv")
    meta = {"model": args.model if actor is not None else None, "args": asdict(args)}
    Path(args.json or out / "results.json").write_text(
        json.dumps(meta | {"results": results}, indent=1))
    if args.gif:
        cfg = load_config("hard")
        hard_gif(cfg, {m: make_policy(m, cfg, actor) for m in args.method}, args.seed,
                 out / "hard_episode.gif", steps=args.steps)
    return results


if __name__ == "__main__":
    main()
