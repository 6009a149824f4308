"""The main job: the paper's 8-quadrotor transport with the distributed wrench controller.

``python -m cotransport_env.demo`` flies ``cotransport_env/data/configs/paper_8quad.yaml`` (2 kg
assembly, 8 robots on a 0.5 m ring, Sec. VI) along a smooth 3D figure-eight, prints a summary and
writes plots like the paper's Fig. 8 (desired vs actual position, Euler angles) and Fig. 9 (|e_p|,
|e_R|).

Before it flies it builds the compiled kernels of ``cotransport_env.precompile`` (on an empty
cache a line says so first, and a progress bar by kernel group runs when the output is a
terminal), so that what a user runs next (``parallel_env()``, ``make_sb3_vec_env``, the
trainers) finds them built.  Its timers share one clock: ``total_s = build_s + first_step_s +
rest_s`` (``build_s`` holds the imports and ``kernels_s``, the kernel groups).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from cotransport_env.files import one_line_errors

if TYPE_CHECKING:
    from cotransport_env.rollout import Trace

# NumPy and the compiled core are imported by the functions that use them, after the options
# are parsed, so that ``--help`` answers at once.


def plot(trace: Trace, out: Path, title: str) -> list[Path]:
    """Write fig8_tracking.png and fig9_errors.png into ``out``; return their paths."""
    import matplotlib
    import numpy as np

    from cotransport_env.files import save_figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = trace.time
    fig, ax = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    for k, name in enumerate("xyz"):
        ax[k, 0].plot(t, trace.reference[:, k], "--", label="desired")
        ax[k, 0].plot(t, trace.position[:, k], label="actual")
        ax[k, 0].set_ylabel(f"{name} [m]")
    ax[0, 0].legend()
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax[k, 1].plot(t, np.degrees(trace.euler[:, k]))
        ax[k, 1].set_ylabel(f"{name} [deg]")
    ax[2, 0].set_xlabel("time [s]")
    ax[2, 1].set_xlabel("time [s]")
    fig.suptitle(f"{title}: position (z down) and Euler angles (cf. Fig. 8)")
    fig.tight_layout()
    paths = [out / "fig8_tracking.png", out / "fig9_errors.png"]
    save_figure(fig, paths[0], dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].semilogy(t, np.maximum(trace.pos_error, 1e-9))
    ax[0].set_ylabel("|e_p| [m]")
    ax[1].semilogy(t, np.maximum(trace.att_error, 1e-9))
    ax[1].set_ylabel("|e_R|")
    ax[1].set_xlabel("time [s]")
    fig.suptitle(f"{title}: tracking errors (cf. Fig. 9)")
    fig.tight_layout()
    save_figure(fig, paths[1], dpi=110)
    plt.close(fig)
    return paths


def parser() -> argparse.ArgumentParser:
    """The demo's options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="paper_8quad",
                   help="scenario name in cotransport_env/data/configs/ or a YAML path "
                        "(default: %(default)s)")
    p.add_argument("--seed", type=int, default=0,
                   help="episode seed: initial errors, noise, disturbances (default: 0)")
    p.add_argument("--steps", type=int, default=None,
                   help="control steps at 100 Hz (default: the config's sim.max_steps)")
    p.add_argument("--out", type=Path, default=Path("outputs/demo"),
                   help="output folder for summary.json and the figures (default: %(default)s)")
    p.add_argument("--no-plot", action="store_true",
                   help="skip fig8_tracking.png and fig9_errors.png")
    return p


def main(argv: list[str] | None = None) -> dict:
    """Run the demo; returns the summary dictionary."""
    args = parser().parse_args(argv)
    start = time.perf_counter()
    print(f"demo: {args.config} with the distributed wrench controller, seed {args.seed}",
          flush=True)  # before the imports, which take seconds on a busy machine
    from cotransport_env.config import load_config
    from cotransport_env.control.distributed import DistributedWrenchController
    from cotransport_env.envs.parallel import kernels_cached
    from cotransport_env.files import write_json
    from cotransport_env.jit import CACHE_ROOT
    from cotransport_env.precompile import COLD_NOTICE, warm_up
    from cotransport_env.rollout import run_episodes, trace

    cfg = load_config(args.config)
    cached = kernels_cached()
    if not cached:
        print(f"{COLD_NOTICE} (cache: {CACHE_ROOT})", flush=True)
    kernels = warm_up(args.config, lines=not cached)
    ctrl = DistributedWrenchController.from_config(cfg)
    marks = [time.perf_counter()]
    flight = trace(run_episodes(cfg, ctrl, [args.seed], args.steps, record=True,
                                on_step=lambda task, t: marks.append(time.perf_counter())))
    end = time.perf_counter()
    summary = {"config": cfg.name, "num_quadrotors": cfg.attachments.num_quadrotors,
               "mass_kg": cfg.payload.mass, "reference": cfg.reference.name,
               "duration_s": float(flight.time[-1]), **flight.summary(),
               "kernels_were_cached": cached, "build_s": marks[0] - start,
               "kernels_s": sum(kernels.values()), "first_step_s": marks[1] - marks[0],
               "rest_s": end - marks[1], "total_s": end - start}
    del summary["wall_time_s"]  # the loop's own timer, started after the set-up: not this clock
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "summary.json", summary, indent=2)
    print(f"{cfg.name}: {summary['num_quadrotors']} quadrotors, {cfg.payload.mass} kg payload, "
          f"{cfg.reference.name} reference, {summary['duration_s']:.1f} s simulated")
    print(f"  RMS position error   {1e3 * summary['rms_position_error_m']:9.4f} mm")
    print(f"  max position error   {1e3 * summary['max_position_error_m']:9.4f} mm")
    print(f"  max attitude error   {summary['max_attitude_error']:9.2e} (|e_R|, eq. 9)")
    print(f"  allocation fallbacks {summary['allocation_fallbacks']:9d} (robot-steps)")
    how = "loaded from the cache" if cached else "compiled"
    print(f"  build                {summary['build_s']:9.2f} s (imports, config; kernels {how}: "
          f"{summary['kernels_s']:.2f} s)")
    print(f"  first step           {summary['first_step_s']:9.2f} s")
    print(f"  {f'other {len(marks) - 2} steps':20s} {summary['rest_s']:9.2f} s")
    print(f"  total                {summary['total_s']:9.2f} s (build + first step + other steps)")
    if not args.no_plot:
        for path in plot(flight, args.out, cfg.name):
            print(f"  wrote {path}")
    print(f"  wrote {args.out / 'summary.json'}")
    return summary


def cli() -> None:
    """The command: ``python -m cotransport_env.demo`` or ``cotransport-demo``."""
    one_line_errors(main, "demo")


if __name__ == "__main__":
    cli()
