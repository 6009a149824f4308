"""Build the compiled kernels now, so that the first run does not wait for them.

``python -m cotransport_env.precompile`` compiles (or loads from the on-disk cache,
``cotransport_env.jit``) every Numba kernel a first run needs, group by group, and prints the
time of each group and the total: one line per group, and a progress bar while it runs when the
output is a terminal (a file gets the lines alone).  It does so by running what a user runs,
once each: a ``parallel_env()`` built, reset and stepped (one copy: the serial step; a tick
each), a batched task of ``PARALLEL_MIN_ENVS`` copies (the parallel step, as
``make_sb3_vec_env`` and the trainers use it), the distributed controller on one and on
many rows, and residual mode's step (``action_mode="residual"``: the controller runs inside the
compiled step, as ``train/ppo_residual.py`` and the RLlib trainer use it), on one copy and on
many.  Running the code paths, rather than listing signatures, compiles exactly the types they
pass.  A second run only loads the cache and takes seconds.  The demo runs the same groups but
residual mode (:func:`warm_up` with :data:`GROUPS`) before it flies, so that a user's next
step finds them built.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Callable
from typing import TextIO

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


def _residual_task(config: str, made: dict) -> None:
    import numpy as np

    from cotransport_env.config import load_config
    from cotransport_env.envs.task import TransportTask
    from cotransport_env.sim.record import PARALLEL_MIN_ENVS

    cfg = load_config(config, action_mode="residual")
    for copies in (1, PARALLEL_MIN_ENVS):  # the step with the controller inside: a second type
        task = TransportTask(cfg, copies)
        task.reset([np.random.default_rng(k) for k in range(copies)])
        task.step(np.zeros((copies, task.num_robots, 4)))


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
environment's three share one environment through the dictionary they are passed): what the
demo flies, so the demo runs these."""
RESIDUAL_GROUPS: dict[str, Callable[[str, dict], None]] = {
    "residual mode (the controller in the step)": _residual_task,
}
"""What precompile builds beyond :data:`GROUPS`: the step with the controller inside it, a
second compile of the fused step that the demo does not fly (a third of precompile's time)."""
COLD_TIME = "about 45 s on an idle core, minutes on a busy machine"
"""What :data:`GROUPS` take on an empty cache (``NUMBA_CACHE_DIR`` empty; Numba compiles on one
thread, so an idle core takes about the CPU time; ``benchmarks/bench_cold_start.py``, the
figures: ``benchmarks/results/design_measurements.md``)."""
COLD_NOTICE = (f"compiling the Numba kernels of the environment, the batched task and the "
               f"controller, once: {COLD_TIME}; later runs load them from the cache in seconds")
"""The line the demo prints before :data:`GROUPS` run on an empty cache."""
PRECOMPILE_COLD_TIME = "about 65 s on an idle core, minutes on a busy machine"
"""What :data:`GROUPS` and :data:`RESIDUAL_GROUPS` take on an empty cache: 1.38 times the
demo's CPU time (70 s against 51 s, each a median of two cold runs interleaved at a load of 7,
session 13) applied to the demo's 44-46 s on an idle core."""
PRECOMPILE_NOTICE = (f"compiling the Numba kernels of the environment, the batched task, the "
                     f"controller and residual mode, once: {PRECOMPILE_COLD_TIME}; later runs "
                     f"load them from the cache in seconds")
"""The line precompile prints before its groups run on an empty cache."""


def _line(label: str, seconds: float) -> str:
    return f"  {label:48s} {seconds:7.1f} s"


def warm_up(config: str, out: TextIO | None = None, lines: bool = True,
            groups: dict[str, Callable[[str, dict], None]] | None = None) -> dict[str, float]:
    """Run every group of ``groups`` (default :data:`GROUPS`) for ``config``; returns
    ``{label: seconds}``.  Prints one line per group to ``out`` (default stdout) as it ends if
    ``lines``, and a progress bar by group while they run only if ``out`` is a terminal."""
    from tqdm import tqdm

    import cotransport_env.envs.parallel as parallel  # the compiled core: loads Numba

    out = sys.stdout if out is None else out
    times: dict[str, float] = {}
    made: dict = {}
    with warnings.catch_warnings(), tqdm((groups or GROUPS).items(), unit="group", file=out,
                                         leave=False, disable=not out.isatty()) as bar:
        warnings.simplefilter("ignore", parallel.NumbaCompileWarning)  # this is the compile
        for label, run in bar:
            bar.set_description(label.split(" (")[0].split(":")[0])
            t = time.perf_counter()
            run(config, made)
            times[label] = time.perf_counter() - t
            if lines:
                tqdm.write(_line(label, times[label]), file=out)
                out.flush()  # a file sees each group as it ends
    return times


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
    start = time.perf_counter()
    import cotransport_env.envs.parallel as parallel  # the compiled core: loads Numba
    from cotransport_env.jit import CACHE_ROOT

    cold = not parallel.kernels_cached()
    times = {"import": time.perf_counter() - start}
    print(f"cotransport_env: {PRECOMPILE_NOTICE if cold else 'loading the Numba kernels'} "
          f"(cache: {CACHE_ROOT})", flush=True)
    print(_line("import", times["import"]), flush=True)
    times |= warm_up(args.config, groups=GROUPS | RESIDUAL_GROUPS)
    times["total"] = time.perf_counter() - start
    print(f"{_line('total (with the import)', times['total'])}; "
          f"kernels cached: {parallel.kernels_cached()}")
    return times


def cli() -> None:
    """The command: ``python -m cotransport_env.precompile``."""
    main()


if __name__ == "__main__":
    cli()
