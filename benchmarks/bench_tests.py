"""How long the default test suite takes, test by test: CPU seconds and wall seconds.

    python benchmarks/bench_tests.py [--name tests] [pytest arguments (default: the suite)]

Writes ``benchmarks/results/<name>.json``: the totals, the load average before and after, and
every test's CPU seconds (this process and the subprocesses it waited for) and wall seconds,
slowest first.  On a loaded machine the CPU seconds estimate the wall time on idle cores (the
suite runs in one process, mostly on one thread).  Issue 33's budget, on 2 idle cores: 5 min
for the default suite, 30 s for any one test.  Measure on a warm Numba cache (run it twice
after a change to the package): the first test that uses a kernel pays its compile.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result


def _cpu() -> float:
    own, children = (resource.getrusage(who)
                     for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


class Timer:
    """A pytest plugin: ``(cpu_s, wall_s)`` of each test's whole protocol (setup, call,
    teardown) by node id."""

    def __init__(self):
        self.times: dict[str, tuple[float, float]] = {}

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        cpu, wall = _cpu(), time.perf_counter()
        yield
        self.times[item.nodeid] = (_cpu() - cpu, time.perf_counter() - wall)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--name", default="tests", help="results file name (default: tests)")
    args, pytest_args = p.parse_known_args()
    timer, load = Timer(), os.getloadavg()[0]
    status = pytest.main(["-q", "-p", "no:cacheprovider", *pytest_args], plugins=[timer])
    rows = sorted(timer.times.items(), key=lambda kv: -kv[1][0])
    cpu, wall = (sum(t[k] for t in timer.times.values()) for k in (0, 1))
    print(f"{len(rows)} tests: {cpu:.1f} s of CPU, {wall:.1f} s wall; slowest by CPU:")
    for node, (c, w) in rows[:15]:
        print(f"  {c:7.2f} s CPU {w:7.2f} s wall  {node}")
    path = write_result(args.name, {
        "pytest_args": pytest_args, "exit_status": int(status), "tests": len(rows),
        "cpu_s": cpu, "wall_s": wall, "load_average": [load, os.getloadavg()[0]],
        "budget": {"suite_s": 300, "test_s": 30, "on": "2 idle cores"},
        "per_test": [{"test": node, "cpu_s": c, "wall_s": w} for node, (c, w) in rows]})
    print("wrote", path)
    sys.exit(int(status))


if __name__ == "__main__":
    main()
