"""A Ray Tune sweep of the residual training (train/ppo_residual.py) over seeds and a
hyperparameter; one results table.

    python train/sweep.py --seeds 0 1 --learning-rate 1e-3 3e-4 --total-timesteps 200000
    python train/sweep.py --address auto ...   # the same sweep on a running Ray cluster

Every trial is one call of ``train.ppo_residual.main`` (the training function of the CLI, with
its run folder, validations and checkpoints) in a Ray worker, with one seed and one learning
rate of the grid; ``--trial-args`` passes any other ``ppo_residual.py`` flags to every trial
(the default is a tiny budget: 2 env copies, short rollouts, one short validation episode).
Trials run as Ray schedules them (``--cpus-per-trial`` each), on this machine or across a
cluster: the script is the same, only ``--address`` changes.  Every node needs this checkout
at the same path (the workers import ``train`` from it) and the ``rllib`` and ``train`` extras;
on several nodes ``--out`` must be a folder every node mounts (Ray Tune copies each trial's
folder there; the table itself is built from the reported numbers).

Writes into ``--out`` (default ``runs/sweep_<YYYYmmdd-HHMMSS>``): Ray Tune's experiment folder
(``tune/``, one trial folder each, holding its ``ppo_residual`` run folder ``run/``) and the
table: ``results.csv`` and ``table.txt`` (printed too), one row per trial: seed, learning
rate, final and best validation RMS position error of the residual policy and of the
controller alone (m), robot-steps, wall time and the Ray node id the trial ran on.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from train.common import UsageError, cli, dataclass_parser

ROOT = Path(__file__).resolve().parents[1]
TINY_TRIAL = ["--num-envs", "2", "--n-steps", "64", "--batch-size", "256", "--n-epochs", "2",
              "--eval-episodes", "1", "--eval-steps", "200", "--teacher", "none",
              "--no-progress-bar"]
COLUMNS = ["trial", "seed", "learning_rate", "rms_pos_final_m", "rms_pos_best_m",
           "rms_pos_controller_m", "timesteps", "wall_s", "node_id", "run_dir"]


@dataclass
class Args:
    """Command-line arguments."""

    config: str = "hard"  # scenario of every trial (data/configs/ name or YAML path)
    seeds: list[int] = field(default_factory=list)  # run seeds (default 0)
    learning_rate: list[float] = field(default_factory=list)  # grid (default 1e-3 3e-4)
    total_timesteps: int = 4096  # robot-steps per trial
    trial_args: str = " ".join(TINY_TRIAL)  # other ppo_residual.py flags of every trial (its
    # --override key=value among them)
    address: str | None = None  # Ray cluster to join ("auto", "HEAD_IP:6379"); default local
    cpus_per_trial: float = 1.0  # Ray CPUs reserved per trial
    out: str | None = None  # output folder (default runs/sweep_<time>)


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse and check ``argv``."""
    p = dataclass_parser(Args, __doc__.split("\n")[0], {"address": str, "out": str})
    args = Args(**vars(p.parse_args(argv)))
    try:
        args.seeds = [int(s) for s in args.seeds] or [0]
        args.learning_rate = [float(x) for x in args.learning_rate] or [1e-3, 3e-4]
    except ValueError as err:
        raise UsageError(f"--seeds/--learning-rate: {err}; allowed: integers >= 0 / floats > 0"
                         ) from None
    if min(args.seeds) < 0:
        raise UsageError(f"--seeds {args.seeds}; allowed: integers >= 0")
    if not min(args.learning_rate) > 0:
        raise UsageError(f"--learning-rate {args.learning_rate}; allowed: floats > 0")
    if args.total_timesteps < 1:
        raise UsageError(f"--total-timesteps {args.total_timesteps}; allowed: an integer >= 1")
    if not args.cpus_per_trial > 0:
        raise UsageError(f"--cpus-per-trial {args.cpus_per_trial}; allowed: a float > 0")
    return args


def trial_argv(args: Args, seed: int, learning_rate: float, run_dir: Path) -> list[str]:
    """The ``ppo_residual.py`` command line of one trial."""
    return ["--config", args.config, "--seed", str(seed), "--learning-rate", repr(learning_rate),
            "--total-timesteps", str(args.total_timesteps), "--run-dir", str(run_dir),
            *args.trial_args.split()]


def curve_summary(curve_csv: Path) -> dict:
    """Final and best validation RMS (m) of the residual and the controller's, from a run's
    ``curve.csv`` (NaN when the run validated nowhere)."""
    rows = list(csv.DictReader(open(curve_csv))) if curve_csv.is_file() else []
    if not rows:
        return {"rms_pos_final_m": math.nan, "rms_pos_best_m": math.nan,
                "rms_pos_controller_m": math.nan, "timesteps": 0}
    residual = [float(r["rms_pos_residual_m"]) for r in rows]
    return {"rms_pos_final_m": residual[-1], "rms_pos_best_m": min(residual),
            "rms_pos_controller_m": float(rows[-1]["rms_pos_controller_m"]),
            "timesteps": int(rows[-1]["timesteps"])}


def make_trainable(args: Args) -> object:
    """The Tune function trainable: one ``ppo_residual.main`` run, its summary reported."""

    def trainable(params: dict) -> None:
        from ray import tune

        from train import ppo_residual

        run_dir = Path(tune.get_context().get_trial_dir()) / "run"
        t0 = time.perf_counter()
        ppo_residual.main(trial_argv(args, params["seed"], params["learning_rate"], run_dir))
        import ray

        tune.report({**curve_summary(run_dir / "curve.csv"), "run_dir": str(run_dir),
                     "wall_s": round(time.perf_counter() - t0, 1),
                     "node_id": ray.get_runtime_context().get_node_id()})

    return trainable


def format_table(rows: list[dict]) -> str:
    """One line per trial, the columns of ``results.csv`` in mm where they are lengths."""
    head = (f"{'trial':<16} {'seed':>4} {'lr':>8} {'final mm':>9} {'best mm':>9} "
            f"{'ctrl mm':>9} {'steps':>8} {'wall s':>7} {'node':>8}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['trial']:<16} {r['seed']:>4} {r['learning_rate']:>8.1e} "
                     f"{1e3 * r['rms_pos_final_m']:>9.2f} {1e3 * r['rms_pos_best_m']:>9.2f} "
                     f"{1e3 * r['rms_pos_controller_m']:>9.2f} {r['timesteps']:>8} "
                     f"{r['wall_s']:>7.1f} {r['node_id'][:8]:>8}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    """Run the grid; write and print the table; return its rows.  The options are parsed
    and checked before Ray and the numerical core are imported."""
    args = parse_args(argv)
    from train.ppo import options as ppo_options
    from train.runs.folder import releases_run_locks

    ppo_options.parse_args(trial_argv(args, 0, 1e-3, Path("x")))  # bad trial flags fail here
    return releases_run_locks(run_grid)(args)


def run_grid(args: Args) -> list[dict]:
    """The Tune grid of ``args``: written into ``--out`` (locked while it runs), printed, and
    returned as rows."""
    import ray
    from ray import tune

    from cotransport_env.files import write_text
    from train.runs.folder import lock_run_dir

    out = Path(args.out or f"runs/sweep_{time.strftime('%Y%m%d-%H%M%S')}").resolve()
    lock_run_dir(out, "--out")
    ray.init(address=args.address, ignore_reinit_error=True, include_dashboard=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}})
    tuner = tune.Tuner(
        tune.with_resources(make_trainable(args), {"cpu": args.cpus_per_trial}),
        param_space={"seed": tune.grid_search(args.seeds),
                     "learning_rate": tune.grid_search(args.learning_rate)},
        run_config=tune.RunConfig(name="tune", storage_path=str(out), verbose=1),
    )
    grid = tuner.fit()
    rows = []
    for result in grid:
        if result.error is not None:
            raise RuntimeError(f"trial {result.path} failed: {result.error}")
        m, p = result.metrics, result.config
        rows.append({"trial": m.get("trial_id", Path(result.path).name), "seed": p["seed"],
                     "learning_rate": p["learning_rate"], **{k: m[k] for k in COLUMNS[3:-1]},
                     "run_dir": str(Path(result.path) / "run")})  # the copy under --out
    rows.sort(key=lambda r: (r["learning_rate"], r["seed"]))
    f = io.StringIO(newline="")
    w = csv.DictWriter(f, fieldnames=COLUMNS)
    w.writeheader()
    w.writerows(rows)
    write_text(out / "results.csv", f.getvalue())
    table = format_table(rows)
    write_text(out / "table.txt", table + "\n")
    print(table)
    print(f"results: {out / 'results.csv'}")
    return rows


def console() -> None:
    """The command: ``python train/sweep.py`` or its console script (``pyproject.toml``)."""
    cli(main)


if __name__ == "__main__":
    console()
