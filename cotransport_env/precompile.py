"""Build the compiled kernels now, so that the first run does not wait for them.

``python -m cotransport_env.precompile`` compiles (or loads from the on-disk cache,
``cotransport_env.jit``) every Numba kernel a first run needs, group by group with a progress
bar, and prints the time of each group and the total.  It does so by running what a user runs,
once each: a ``parallel_env()`` built, reset and stepped (one copy: the serial step; a tick
each), a batched task of ``PARALLEL_MIN_ENVS`` copies (the parallel step, as
``make_sb3_vec_env`` and the trainers use it), and the distributed controller on one and on
many rows.  Running the code paths, rather than listing signatures, compiles exactly the types
they pass.  A second run only loads the cache and takes seconds.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

# NumPy and the compiled core are imported by the groups, after the options are parsed, so that
# ``--help`` answers at once.


def _build(config: str, made: dict) -> None:
    from cotransport_env.envs.parallel import parallel_env

    made["env"] = parallel_env(config)


def _reset(config: str, made: dict) -> None:
    made["env"].reset(seed=0)


def _step(config: str, made: dict) -> None:
    import numpy as np

    env = made.pop("env")
    env.step({a: np.zeros(4, np.float32) for a in env.agents})
    env.close()


def _batched_task(config: str, made: dict) -> None:
    import numpy as np

    from cotransport_env.config import load_config
    from cotransport_env.envs.task import TransportTask
    from cotransport_env.sim.record import PARALLEL_MIN_ENVS

    task = TransportTask(load_config(config), PARALLEL_MIN_ENVS)
    task.reset([np.random.default_rng(k) for k in range(PARALLEL_MIN_ENVS)])
    task.step(np.zeros((PARALLEL_MIN_ENVS, task.num_robots, 4)))


def _controller(config: str, made: dict) -> None:
    import numpy as np

    from cotransport_env.config import load_config
    from cotransport_env.control.distributed import PARALLEL_MIN_ROWS, DistributedWrenchController
    from cotransport_env.envs.task import TransportTask

    cfg = load_config(config)
    ctrl = DistributedWrenchController.from_config(cfg)
    task = TransportTask(cfg, 1)
    obs = task.reset([np.random.default_rng(0)])  # (1, N, OBS_DIM): real observations
    ctrl.thrusts_and_fallback(obs)  # serial kernel
    rows = -(-PARALLEL_MIN_ROWS // obs.shape[1])
    ctrl.thrusts_and_fallback(np.repeat(obs, rows, axis=0))  # parallel kernel


GROUPS: dict[str, Callable[[str, dict], None]] = {
    "environment: parallel_env()": _build,
    "environment: reset": _reset,
    "environment: first step": _step,
    "batched task (parallel step)": _batched_task,
    "distributed controller (serial and parallel)": _controller,
}
"""Label -> the run that compiles that group's kernels, in the order of a first run (the
environment's three share one environment through the dictionary they are passed)."""


def parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="paper_8quad",
                   help="scenario name in cotransport_env/data/configs/ or a YAML path whose "
                        "kernels to build (default: %(default)s)")
    return p


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Run every group; returns ``{label: seconds}`` with ``"total"``."""
    args = parser().parse_args(argv)
    from tqdm import tqdm

    start = time.perf_counter()
    import cotransport_env.envs.parallel as parallel  # the compiled core: loads Numba
    from cotransport_env.jit import CACHE_ROOT

    cold = not parallel.kernels_cached()
    times = {"import": time.perf_counter() - start}
    print(f"cotransport_env: {'compiling' if cold else 'loading'} the Numba kernels "
          f"(cache: {CACHE_ROOT})")
    print(f"  {'import':48s} {times['import']:7.1f} s")
    made: dict = {}
    with warnings.catch_warnings(), tqdm(GROUPS.items(), unit="group") as bar:
        warnings.simplefilter("ignore", parallel.NumbaCompileWarning)  # this is the compile
        for label, run in bar:
            bar.set_description(label.split(" (")[0].split(":")[0])
            t = time.perf_counter()
            run(args.config, made)
            times[label] = time.perf_counter() - t
            bar.write(f"  {label:48s} {times[label]:7.1f} s")
    times["total"] = time.perf_counter() - start
    print(f"  {'total (with the import)':48s} {times['total']:7.1f} s; "
          f"kernels cached: {parallel.kernels_cached()}")
    return times


def cli() -> None:
    """The command: ``python -m cotransport_env.precompile``."""
    main()


if __name__ == "__main__":
    cli()
