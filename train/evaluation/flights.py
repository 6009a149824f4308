"""Worker processes for the evaluation: the (cell, policy) runs of a suite flown in parallel.

Each run is independent and deterministic (a fresh policy from its factory, episodes seeded
by their own seeds), so flying the runs in other processes changes no number, only the wall
time (``tests/test_eval_jobs.py`` checks that two workers give the results of one process).
Most of a run's time is single-threaded (Numba's parallel loops start only at large batches),
so on 2 cores two workers about halve the default run of the three suites.

Workers start with ``spawn``, not ``fork``: a forked child of a process that has already used
Numba's thread pool or torch can deadlock.  Each worker builds the policy factories once, at
start, from a picklable callable (``train.evaluation.run.policy_factories`` bound to the parsed
options); the parent has already checked every name and model, and shown the warnings of
loading the cells, so the workers do not repeat them.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor

AUTO_MAX_JOBS = 4
"""Most worker processes ``jobs = 0`` (auto) starts, however many CPUs there are."""
AUTO_MIN_WORK = 1_000_000
"""Episode-steps (summed over every run) from which ``jobs = 0`` uses workers: below it, a run
takes about a minute or less in one process, and starting workers (a few seconds each, to
import the package and load the compiled kernels) is not worth it."""

_POLICIES: dict[str, Callable] = {}


PARENT_POLL_S = 1.0
"""s between a worker's checks that the evaluation that started it is still running."""


def exit_with_parent(parent: int, poll: float = PARENT_POLL_S) -> threading.Thread:
    """A daemon thread that ends this process once ``parent`` (a process id) is gone: a worker
    whose evaluation was killed would otherwise fly its run to the end (minutes of CPU) before
    it finds the queue closed.  Polls ``os.getppid()``, which changes when the parent dies."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        os._exit(1)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread


def start_worker(build: Callable[[], dict[str, Callable]], parent: int | None = None) -> None:
    """A worker's initializer: hold ``build()``'s factories (and show no warnings again), and
    exit when ``parent`` (the evaluation's process id) dies.  A Ctrl-C reaches the whole
    process group: workers ignore it, and the evaluation ends them (:func:`running`)."""
    if parent is not None:
        exit_with_parent(parent)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    warnings.simplefilter("ignore")  # the parent has shown each warning once
    _POLICIES.update(build())


def worker_policy(name: str) -> Callable:
    """The factory ``name`` of this worker (``train.evaluation.scoring.fly_run`` flies it)."""
    return _POLICIES[name]


def available_cpus() -> int:
    """CPUs this process may run on (its affinity where the OS tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def resolve_jobs(jobs: int, work: int, runs: int) -> int:
    """Worker processes to use: ``jobs`` when it is positive; for ``jobs = 0`` (auto), one (no
    workers) when the whole evaluation holds fewer than :data:`AUTO_MIN_WORK` episode-steps
    or a single run, else the available CPUs, at most :data:`AUTO_MAX_JOBS` and ``runs``."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0:
        raise ValueError(f"jobs = {jobs!r}; allowed: an integer >= 0 (0: auto)")
    if jobs:
        return jobs
    if work < AUTO_MIN_WORK or runs < 2:
        return 1
    return max(1, min(available_cpus(), AUTO_MAX_JOBS, runs))


def worker_pool(jobs: int, build: Callable[[], dict[str, Callable]]) -> ProcessPoolExecutor:
    """``jobs`` spawned workers, each holding ``build()``'s policy factories (see module)."""
    return ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=start_worker, initargs=(build, os.getpid()))


@contextlib.contextmanager
def running(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """``pool`` for the block, shut down after it.  When the block raises (a Ctrl-C among
    others), the queued runs are cancelled and the workers terminated at once: a plain
    shutdown flies every queued run first (SIGINT took 79 s to end an evaluation)."""
    try:
        yield pool
    except BaseException:
        workers = list(pool._processes.values())  # no public way to stop a running task
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            worker.terminate()
        for worker in workers:
            worker.join(5.0)
        raise
    pool.shutdown()


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
