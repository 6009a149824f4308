"""A first run that does not surprise (issue 22 item 4): ``python -m cotransport_env.precompile``
answers ``--help`` without the compiled core and leaves every kernel of a first run in the
cache; the demo prints the first step (the compilation, on a cold cache) apart from the rest."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cotransport_env.precompile import GROUPS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = {"numba", "scipy", "torch", "stable_baselines3"}

CACHED = """
import json
from cotransport_env.control.distributed import controller_kernel, controller_kernel_parallel
from cotransport_env.envs.parallel import kernels_cached
from cotransport_env.envs.step import task_step_parallel
from cotransport_env.jit import is_cached
print(json.dumps({"kernels_cached": kernels_cached(),
                  "task_step_parallel": is_cached(task_step_parallel),
                  "controller_kernel": is_cached(controller_kernel),
                  "controller_kernel_parallel": is_cached(controller_kernel_parallel)}))
"""
"""Prints which kernels the cache holds (a fresh process: nothing compiled in it yet)."""


def _run(args: list[str], env: dict | None = None) -> subprocess.CompletedProcess:
    env = os.environ | {"PYTHONPATH": str(ROOT)} | (env or {})
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=1800)


def test_help_parses_before_the_numerical_core():
    out = _run(["-X", "importtime", "-m", "cotransport_env.precompile", "--help"])
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage:") and "--config" in out.stdout
    loaded = {n.split(".")[0] for n in re.findall(r"^import time:\s+\d+ \|\s+\d+ \|\s*([\w.]+)",
                                                  out.stderr, flags=re.M)}
    assert "argparse" in loaded  # the report was read
    assert not loaded & HEAVY, sorted(loaded & HEAVY)


@pytest.mark.slow
def test_precompile_fills_an_empty_cache(tmp_path):
    """On an empty ``NUMBA_CACHE_DIR`` nothing is cached; after precompile, a new process finds
    the serial step (``kernels_cached``), the parallel step and both controller kernels."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    before = _run(["-c", CACHED], env)
    assert before.returncode == 0, before.stderr[-2000:]
    assert not any(json.loads(before.stdout).values()), before.stdout
    out = _run(["-m", "cotransport_env.precompile"], env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert re.search(r"total \(with the import\)\s+[\d.]+ s; kernels cached: True", out.stdout)
    timed = re.findall(r"^  (\S.*?) +[\d.]+ s$", out.stdout, flags=re.M)
    assert timed == ["import", *GROUPS], out.stdout
    after = _run(["-c", CACHED], env)
    assert after.returncode == 0, after.stderr[-2000:]
    assert all(json.loads(after.stdout).values()), after.stdout


def test_demo_prints_first_step_apart_from_the_simulation(tmp_path, capsys):
    from cotransport_env import demo

    summary = demo.main(["--steps", "4", "--no-plot", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    first = re.search(r"^  first step +([\d.]+) s \(set-up; (kernels loaded|Numba compilation)",
                      text, flags=re.M)
    rest = re.search(r"^  simulation +([\d.]+) s \(the other 3 steps\)$", text, flags=re.M)
    assert first and rest, text
    assert "wall time" not in text
    # The loop's own timer (which starts after the set-up) covers the three later steps.
    assert 0 < summary["simulation_s"] <= summary["wall_time_s"]
    assert summary["first_step_s"] > 0
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["first_step_s"] == summary["first_step_s"]
    assert isinstance(saved["kernels_were_cached"], bool)


def test_compile_warning_names_the_measured_time_and_the_command(monkeypatch):
    import cotransport_env.envs.parallel as parallel

    monkeypatch.setattr(parallel, "_compile_notice_given", False)
    monkeypatch.setattr(parallel, "kernels_cached", lambda: False)  # a cold cache
    with pytest.warns(parallel.NumbaCompileWarning) as caught:
        parallel.notify_first_compile()
    text = str(caught[0].message)
    assert "python -m cotransport_env.precompile" in text
    # the measured idle figure (benchmarks/bench_cold_start.py) and the range under load
    assert re.search(r"\b\d+ s on 2 idle cores\b", text), text
    assert re.search(r"\b\d+-\d+ s on a busy machine\b", text), text
