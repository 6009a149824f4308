"""The computations, figures and report of ``python -m cotransport_env.report.reproduce``
(the command and its options are in :mod:`cotransport_env.report.reproduce`, which imports this
module after parsing them, so that ``--help`` answers without the numerical core)."""


from __future__ import annotations

import argparse
import json
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from cotransport_env.config import Config, load_config
from cotransport_env.control.allocation import allocate, feasible_segment
from cotransport_env.files import save_figure, write_text
from cotransport_env.physics.geometry import control_mixing, ring_layout
from cotransport_env.report import tables
from cotransport_env.report.figures import COURSE, PolicyFactory, course_figures, course_flights

TABLES = ["--worlds", "4", "--courses", "1"]  # cotransport_env.report.tables, small enough for here
QUICK_TABLES = ["--worlds", "2", "--first-world", "1", "--courses", "0"]




def _robot(cfg: Config) -> tuple[float, float, float, str]:
    q = cfg.quadrotor
    return q.moment_arm, q.yaw_coefficient, q.f_max, q.rotor_layout


def pair_profile(cfg: Config, tau: np.ndarray) -> dict[str, np.ndarray]:
    """The y-torque (N m, object frame = robot i's control frame, ``alpha_i = 0``) of the pair
    (i, j), ``alpha_j = -pi``, at hover thrust, for commands ``tau_cy^i = tau`` (so
    ``tau_cy^j = -tau``).

    Returns ``tau``, ``i`` and ``j`` (each robot's output without compensation: problem (14)
    with the y row replaced by its nearest feasible value, eqs. 19-20; j's in i's frame),
    ``pair`` (their sum, eq. 21), ``compensated`` (both with eqs. 22-25) and ``p_star``.
    """
    r, c, f_max, layout = _robot(cfg)
    N, d = cfg.attachments.num_quadrotors, cfg.attachments.radius
    w = np.stack([np.full_like(tau, cfg.payload.mass * cfg.payload.gravity / N), 0 * tau, tau,
                  0 * tau], -1)
    out = {"tau": tau}
    comp = []
    for name, alpha, sign in (("i", 0.0, 1.0), ("j", -np.pi, -1.0)):
        seg = feasible_segment(w, d, alpha, r, c, f_max, layout)
        out[name] = sign * np.clip(seg["w_c"][:, 2], seg["y_lo"], seg["y_hi"])
        res = allocate(w, d, alpha, r, c, f_max, layout=layout)
        comp.append(sign * res.y_torque)
        out["p_star"] = res.p_star
    out["pair"] = out["i"] + out["j"]
    out["compensated"] = comp[0] + comp[1]
    return out


def proposition1_check(cfg: Config, n: int, rng: np.random.Generator) -> dict:
    """Pairs of a centro-symmetric ring under random shares: where every robot has
    ``p_min < 0 < p_max`` and ``|tau_cy| <= p*``, the pair's y-torque must be ``2 tau_cy^i``
    exactly (Proposition 1).  Returns the count and the largest error, N m."""
    r, c, f_max, layout = _robot(cfg)
    N = cfg.attachments.num_quadrotors
    d, alpha = ring_layout(N, cfg.attachments.radius)
    hover = cfg.payload.mass * cfg.payload.gravity / N
    w = np.column_stack([hover * rng.uniform(0.8, 1.2, n), rng.normal(0, 0.05, (n, 3))])
    res = allocate(w[:, None, :], d, alpha, r, c, f_max, layout=layout)  # (n, N)
    cy = -np.sin(alpha) * w[:, 1:2] + np.cos(alpha) * w[:, 2:3]  # control-frame y commands
    half = N // 2
    pair = res.y_torque[:, :half] - res.y_torque[:, half:]  # partner at alpha - pi, frame flip
    ok = (res.feasible & (res.p_min < 0) & (res.p_max > 0)
          & (np.abs(cy) <= res.p_star)).reshape(n, N)
    both = ok[:, :half] & ok[:, half:]
    err = np.abs(pair - 2 * cy[:, :half])[both]
    return {"pairs": int(both.sum()), "of": int(both.size),
            "max_error_Nm": float(err.max()) if err.size else float("nan")}


def allocation_vs_lp(cfg: Config, n: int, rng: np.random.Generator) -> dict:
    """The closed-form y-torque interval of (14) (:func:`feasible_segment`) against scipy's
    HiGHS: min and max of row 3 of ``W_c f`` over ``0 <= f <= f_max`` with rows 1, 2, 4 fixed;
    and feasibility agreement.  Returns counts and the largest end-point difference, N m."""
    r, c, f_max, layout = _robot(cfg)
    N = cfg.attachments.num_quadrotors
    hover = cfg.payload.mass * cfg.payload.gravity / N
    w = np.column_stack([hover * rng.uniform(0.5, 1.5, n), rng.normal(0, 0.03, (n, 3))])
    d = rng.uniform(0.2, 0.8, n)
    alpha = rng.uniform(-np.pi, np.pi, n)
    seg = feasible_segment(w, d, alpha, r, c, f_max, layout)
    W = control_mixing(d, alpha, layout, r, c)
    worst, agree, feasible = 0.0, 0, 0
    for k in range(n):
        rows = W[k][[0, 1, 3]]
        b = seg["w_c"][k][[0, 1, 3]]
        ends = []
        for sign in (1.0, -1.0):
            lp = linprog(sign * W[k][2], A_eq=rows, b_eq=b, bounds=[(0, f_max)] * 4,
                         method="highs")
            ends.append(sign * lp.fun if lp.status == 0 else np.nan)
        lp_ok = np.isfinite(ends[0])
        ours_ok = seg["y_lo"][k] <= seg["y_hi"][k] + 1e-12
        agree += lp_ok == ours_ok
        if lp_ok and ours_ok:
            feasible += 1
            worst = max(worst, abs(ends[0] - seg["y_lo"][k]), abs(ends[1] - seg["y_hi"][k]))
    return {"problems": n, "feasibility_agrees": int(agree), "feasible": feasible,
            "max_endpoint_error_Nm": worst}


def _fig4(profile: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    t = profile["tau"]
    ax[0].plot(t, profile["i"], label="robot i (19)")
    ax[0].plot(t, profile["j"], label="robot j in i's frame (20)")
    ax[1].plot(t, profile["pair"], "b", label="pair, uncompensated (21)")
    ax[1].plot(t, profile["compensated"], "r", lw=1, label="pair, compensated (22)-(25)")
    ax[1].plot(t, 2 * t, "g--", label="desired 2 tau_cy")
    p = float(np.nanmin(profile["p_star"]))
    ax[1].axvspan(-p, p, color="0.9", label="|tau_cy| <= p*")
    for a in ax:
        a.set_xlabel("tau_cy^i (N m)")
        a.set_ylabel("y-torque (N m)")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    ax[1].set_ylim(-2.5, 2.5)
    fig.suptitle("Fig. 4: a pair's y-torque profile at hover thrust")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _table(header: list[str], rows: list[list]) -> str:
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def run(args: argparse.Namespace, peers: Mapping[str, PolicyFactory] | None,
        command: str) -> dict:
    """Run everything for the parsed options of ``python -m cotransport_env.report.reproduce`` (see
    :func:`.reproduce.main` for ``peers`` and ``command``); returns the numbers
    of ``report.json``."""
    peers = dict(peers or {})
    import matplotlib

    matplotlib.use("Agg")
    out, quick = args.out, args.quick
    out.mkdir(parents=True, exist_ok=True)
    cmd = command.format(out=out) + (" --quick" if quick else "")
    rng = np.random.default_rng(0)
    started = time.perf_counter()
    cfg = load_config("paper_8quad")
    report: dict = {"command": cmd}

    profile = pair_profile(cfg, np.linspace(-2.0, 2.0, 401 if not quick else 81))
    figures = [_fig4(profile, out / "fig4_pair_torque.png")]
    band = np.abs(profile["tau"]) <= np.nanmin(profile["p_star"])
    report["fig4_max_error_in_band_Nm"] = float(np.max(np.abs(
        profile["compensated"] - 2 * profile["tau"])[band]))
    report["proposition1"] = proposition1_check(cfg, 200 if quick else 5000, rng)
    report["allocation_vs_lp"] = allocation_vs_lp(cfg, 50 if quick else 1000, rng)

    from cotransport_env.trajectory.fig5_7 import main as fig5_7

    budget = ["--max-outer", "2"] if quick else []
    traj = fig5_7(["--out", str(out / "fig5-7"), *budget])
    figures += sorted((out / "fig5-7").glob("*.png"))
    report["algorithm1"] = {k: traj[k] for k in ("success", "converged", "t_max_s")
                            if k in traj}
    report["algorithm1"]["durations_s"] = traj.get("durations_s")
    report["algorithm1"]["total_s"] = traj["Algorithm 1"]["duration_s"]
    report["algorithm1"]["handpicked_total_s"] = traj["snap only, hand-picked times"][
        "duration_s"]

    seeds = list(range(args.seeds if args.seeds else (2 if quick else 20)))
    flights = course_flights(seeds, 300 if quick else None, peers)
    figures += course_figures(flights, out)
    report["course"] = {name: {label: {k: v for k, v in row.items()
                                       if k not in ("episodes", "bands")}
                               for label, row in rows.items()}
                        for name, rows in flights.items() if name not in ("snapshots", "cfg")}
    report["snapshot_times_s"] = [s.time for s in flights["snapshots"]]
    arrays = {f"{name.split()[0]}/{label}/{q}/{part}": getattr(b, part).astype(np.float32)
              for name, rows in flights.items() if name.startswith("fig")
              for label, row in rows.items() for q, b in row["bands"].items()
              for part in ("time", "mean", "low", "high")}
    np.savez_compressed(out / "bands.npz", **arrays)
    options = QUICK_TABLES if quick else TABLES
    report["tables"] = tables.run(tables.parser().parse_args(options), progress=False)
    report["tables"]["command"] = " ".join([tables.COMMAND, *options])  # writes nothing here
    report["wall_time_s"] = time.perf_counter() - started
    report["figures"] = [str(f.relative_to(out)) for f in figures]
    write_text(out / "report.json", json.dumps(report, indent=2, default=float))
    write_text(out / "report.md", _markdown(report, quick))
    print(f"wrote {out / 'report.md'} and {len(figures)} figures in "
          f"{report['wall_time_s']:.0f} s")
    return report


def _markdown(r: dict, quick: bool) -> str:
    cmd = r["command"]
    p1, lp, a1 = r["proposition1"], r["allocation_vs_lp"], r["algorithm1"]
    course = [[name, label, f"{c['collision_free']}/{c['seeds']}", c["min_clearance_m"],
               1e3 * c["rms_position_error_m"], 1e3 * c["ss_rms_position_error_m"],
               1e3 * c["max_position_error_m"], c["max_attitude_error"],
               c["allocation_fallbacks"]]
              for name, rows in r["course"].items() for label, c in rows.items()]
    seeds = next(iter(r["course"]["nominal"].values()))["seeds"]
    note = ("\n**Reduced run (`--quick`)**: fewer samples, seeds and steps; not the paper's "
            "numbers.\n" if quick else "")
    return f"""# The paper reproduced

Made by `{cmd}` in {r['wall_time_s']:.0f} s; every table and figure below comes from that
command (`report.json` has the same numbers).{note}

## Fig. 4 and Proposition 1: a pair's y-torque

![Fig. 4](fig4_pair_torque.png)

Without compensation the pair's output (blue) has a deadband and +1 slopes (eq. 21); with
eqs. (22)-(25) it is the desired `2 tau_cy` (green) inside `|tau_cy| <= p*`: largest error
{r['fig4_max_error_in_band_Nm']:.2e} N m on the figure's sweep.

Random shares on the 8-robot ring (function `reproduce_run.proposition1_check`):

{_table(["pairs meeting the conditions", "pairs", "max abs(pair - 2 tau_cy) (N m)"],
        [[p1["pairs"], p1["of"], p1["max_error_Nm"]]])}

## Allocation against linear programs

The closed-form y-torque interval of problem (14) against HiGHS (min and max of row 3 of
`W_c f`, rows 1, 2, 4 fixed, `0 <= f <= f_max`), random shares, distances and angles
(`reproduce_run.allocation_vs_lp`):

{_table(["problems", "feasibility agrees", "feasible", "max end-point difference (N m)"],
        [[lp["problems"], lp["feasibility_agrees"], lp["feasible"],
          lp["max_endpoint_error_Nm"]]])}

## Fig. 5-7: Algorithm 1

Same as `python -m cotransport_env.trajectory.fig5_7 --out fig5-7`: total
{a1['total_s']:.2f} s against {a1['handpicked_total_s']:.2f} s of hand-picked times that
violate the bounds; segment times {a1['durations_s']} s; see `fig5-7/summary.json`.

![Fig. 5](fig5-7/fig5_trajectory.png) ![Fig. 6](fig5-7/fig6_thrust.png)
![Fig. 7](fig5-7/fig7_moments.png)

## Fig. 8-11: the Fig. 10 course

`cotransport_env/data/configs/{COURSE}.yaml`: from the start, over a wall standing on the floor,
under a wall hanging from the ceiling and around a floor-to-ceiling pillar
(`worlds.maneuvers_world`); the reference
was planned around the boxes by `planning.maneuvers_course` (stored; a "collision" ends an
episode). Fig. 8 is seed 0 of the nominal flight; Figs. 9 and 11 show the mean and the 10-90 %
band over {seeds} seeds (`bands.npz` has the arrays, float32), the paper's controller on the
left and, where given, the project's other policies on the right (the peers of
`python -m train.reproduce`); a step after a termination counts at the scenario's tube radius.
Means over the seeds of per-seed RMS; "steady" is the last half:

{_table(["conditions", "policy", "collision-free", "min clearance (m)", "RMS abs(e_p) (mm)",
         "steady RMS (mm)", "max abs(e_p) (mm)", "max abs(e_R)", "fallbacks"], course)}

![Fig. 8](fig8_tracking.png) ![Fig. 9](fig9_errors.png) ![Fig. 11](fig11_errors.png)

![Fig. 10](fig10_course.png)

## The planner and Algorithm 1 on random families

The first worlds and courses of the seeded families, in this run. The full families (50
worlds, 10 courses) take several minutes, so they have their own command,
`{tables.FULL_COMMAND}`, and a precomputed copy in the repository,
`docs/reproduce/tables/tables.md` (named, not linked: this report may be in any folder).
Seconds depend on the machine and its load; the other columns do not (every budget is a
count).

{tables.markdown(r["tables"])}"""

