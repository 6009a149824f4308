"""What ``train/evaluate.py`` writes: the text table, the CSVs, the JSON and the error plots
of a suite run's results (``{cell: {summary, compare, gap_closed, ...}}``, see
``train.evaluation.scoring.evaluate_suite``)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from cotransport_env.files import save_figure, text_file
from train.evaluation.scoring import CellRun
from train.readme_table import rate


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
          "half or more never do); fallbacks: mean robot-steps.\nsuccess: episodes not "
          "terminated [Wilson 95 % interval]; a terminated episode counts at the tube radius\n"
          "(position) and |e_R| = 1 (attitude) for the rest of the horizon.\n'gap closed': (best "
          "baseline - policy) / (best baseline - best centralised row (named)) of the means, "
          "'of' the gap\nin mm (n/a: no gap); the centralised rows fuse all robots' "
          "measurements and know the true attachments:\nnot policies of the setting, and "
          "limits of information at the baselines' gains, not of control.")


def format_table(results: dict, baselines: tuple[str, ...]) -> str:
    """Mean [95 % interval] per cell and policy, then the paired differences (< 120 chars);
    ``baselines``: the policies compared with the controller only."""
    head = (f"{'cell':<13} {'policy':<15} {'rms_pos mm':>20} {'ss_rms_pos mm':>20} "
            f"{'max_pos mm':>10} {'settle s':>8} {'success %':>13} {'fallbacks':>9}")
    lines = [head, "-" * len(head)]
    for cell, res in results.items():
        for pol, s in res["summary"].items():
            settle = s["settle_time"]["median"]
            settle = f"{settle:.3g}" if math.isfinite(settle) else "never"
            lines.append(
                f"{cell:<13.13} {pol:<15.15} {_ci(s['rms_pos'], 1e3):>20} "
                f"{_ci(s['ss_rms_pos'], 1e3):>20} {1e3 * s['max_pos']['mean']:>10.3g} "
                f"{settle:>8} {rate(s['success']):>13} "
                f"{s['fallbacks']['mean']:>9.3g}")
        for pair, c in res["compare"].items():
            pol, _, base = pair.partition(" - ")
            if base != "best" and not (pol in baselines and base == "controller"):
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
    with text_file(out / "results.csv") as f:
        w = csv.writer(f)
        w.writerow(["cell", "policy", "metric", "mean", "ci95_lo", "ci95_hi"])
        for cell, res in results.items():
            for pol, s in res["summary"].items():
                for metric, v in s.items():
                    w.writerow([cell, pol, metric, v["mean"], v["lo"], v["hi"]])
    with text_file(out / "comparisons.csv") as f:
        w = csv.writer(f)
        w.writerow(["cell", "policy", "baseline", "metric", "mean_difference", "ci95_lo",
                    "ci95_hi", "pairs", "relative_change"])
        for cell, res in results.items():
            for pair, c in res["compare"].items():
                pol, _, base = pair.partition(" - ")
                for metric, v in c.items():
                    w.writerow([cell, pol, v.get("baseline", base), metric, v["mean"], v["lo"],
                                v["hi"], v["n"], v["relative"]])
    with text_file(out / "gap_closed.csv") as f:
        w = csv.writer(f)
        w.writerow(["cell", "policy", "metric", "share", "mean", "baseline", "baseline_mean",
                    "reference", "reference_mean"])
        for cell, res in results.items():
            for pol, g in res.get("gap_closed", {}).items():
                for metric, v in g.items():
                    w.writerow([cell, pol, metric, v["share"], v["mean"], v["baseline"],
                                v["baseline_mean"], v["reference"], v["reference_mean"]])


def jsonable(x: object) -> object:
    """Non-finite floats -> None (strict JSON); numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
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
    save_figure(fig, path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
