"""A first run that does not surprise (issue 22 item 4, issue 35 item 1):
``python -m cotransport_env.precompile`` answers ``--help`` without the compiled core, leaves
every kernel of a first run in the cache and prints clean lines to a file; the demo says what
it compiles before the imports that take seconds, leaves the cache as precompile does, and its
timers add up on one clock."""

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from cotransport_env.precompile import GROUPS, RESIDUAL_GROUPS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = {"numba", "scipy", "torch", "stable_baselines3"}

CACHED = """
import json
from cotransport_env.control.distributed import controller_kernel, controller_kernel_parallel
from cotransport_env.envs.parallel import kernels_cached
from cotransport_env.envs.step import _controller_envs, task_step_parallel
from cotransport_env.jit import is_cached
print(json.dumps({"kernels_cached": kernels_cached(),
                  "task_step_parallel": is_cached(task_step_parallel),
                  "residual_mode": is_cached(_controller_envs),
                  "controller_kernel": is_cached(controller_kernel),
                  "controller_kernel_parallel": is_cached(controller_kernel_parallel)}))
"""
"""Prints which kernels the cache holds (a fresh process: nothing compiled in it yet)."""


def _run(args: list[str], env: dict | None = None, cwd: Path = ROOT,
         merged: bool = False) -> subprocess.CompletedProcess:
    """``python args``; ``merged``: stderr into stdout in the order written (``> file 2>&1``)."""
    env = os.environ | {"PYTHONPATH": str(ROOT)} | (env or {})
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT if merged else subprocess.PIPE, text=True,
                          timeout=3600)


def _clean(text: str) -> None:
    """Lines as a file should get them: no carriage returns, no progress bar."""
    assert "\r" not in text and "group/s" not in text and "%|" not in text, text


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
    the serial step (``kernels_cached``), the parallel step, both controller kernels and
    residual mode's step."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    before = _run(["-c", CACHED], env)
    assert before.returncode == 0, before.stderr[-2000:]
    assert not any(json.loads(before.stdout).values()), before.stdout
    out = _run(["-m", "cotransport_env.precompile"], env, merged=True)  # > file 2>&1
    assert out.returncode == 0, out.stdout[-2000:]
    _clean(out.stdout)
    assert out.stdout.startswith("cotransport_env: compiling the Numba kernels"), out.stdout
    assert re.search(r"total \(with the import\)\s+[\d.]+ s; kernels cached: True", out.stdout)
    timed = re.findall(r"^  (\S.*?) +[\d.]+ s$", out.stdout, flags=re.M)
    assert timed == ["import", *GROUPS, *RESIDUAL_GROUPS], out.stdout
    after = _run(["-c", CACHED], env)
    assert after.returncode == 0, after.stderr[-2000:]
    assert all(json.loads(after.stdout).values()), after.stdout


@pytest.mark.slow
def test_a_cold_demo_says_so_first_and_leaves_what_precompile_would(tmp_path):
    """On an empty cache, run as ``python -m cotransport_env.demo > file 2>&1`` from an empty
    folder: its first line comes before Numba is imported, the compile notice (with its
    duration) before the first kernel group, the lines are clean, and afterwards a new process
    finds every kernel that precompile builds but residual mode's, which the demo does not fly
    (and so does not compile)."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    (tmp_path / "work").mkdir()
    out = _run(["-X", "importtime", "-m", "cotransport_env.demo", "--steps", "5", "--no-plot",
                "--out", "demo"], env, cwd=tmp_path / "work", merged=True)
    assert out.returncode == 0, out.stdout[-3000:]
    _clean(out.stdout)
    lines = out.stdout.splitlines()
    said = [k for k, line in enumerate(lines) if not line.startswith("import time:")]
    # importtime reports a module when it is loaded: numba's first submodule comes soonest
    numba = next(k for k, line in enumerate(lines) if re.search(r"\|\s+numba(\.|$)", line))
    assert lines[said[0]].startswith("demo: paper_8quad") and said[0] < numba
    notice = next(k for k in said if lines[k].startswith("compiling the Numba kernels"))
    assert re.search(r"once: about \d+ s on an idle core", lines[notice]), lines[notice]
    timed = [re.match(r"^  (\S.*?) +[\d.]+ s$", lines[k]) for k in said if k > notice]
    assert [m[1] for m in timed if m][:len(GROUPS)] == list(GROUPS)
    summary = json.loads((tmp_path / "work" / "demo" / "summary.json").read_text())
    assert summary["kernels_were_cached"] is False
    after = _run(["-c", CACHED], env)
    assert after.returncode == 0, after.stderr[-2000:]
    cached = json.loads(after.stdout)
    assert cached.pop("residual_mode") is False and all(cached.values()), after.stdout


def test_demo_timers_add_up_on_one_clock(tmp_path, capsys):
    from cotransport_env import demo

    summary = demo.main(["--steps", "4", "--no-plot", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert text.startswith("demo: paper_8quad with the distributed wrench controller, seed 0\n")
    parts = summary["build_s"] + summary["first_step_s"] + summary["rest_s"]
    assert summary["total_s"] == pytest.approx(parts, rel=1e-12)
    assert 0 < summary["kernels_s"] < summary["build_s"] and summary["first_step_s"] > 0
    assert "wall_time_s" not in summary  # the loop's own timer started elsewhere
    shown = {name: float(value) for name, value in re.findall(
        r"^  (build|first step|other 3 steps|total) +([\d.]+) s", text, flags=re.M)}
    assert shown == {"build": round(summary["build_s"], 2),
                     "first step": round(summary["first_step_s"], 2),
                     "other 3 steps": round(summary["rest_s"], 2),
                     "total": round(summary["total_s"], 2)}, text
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["total_s"] == summary["total_s"]
    assert isinstance(saved["kernels_were_cached"], bool)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("stream", [io.StringIO, _Terminal])
def test_warm_up_draws_a_bar_only_on_a_terminal(stream):
    from cotransport_env.precompile import warm_up

    ran = []
    groups = {f"group {k}": lambda config, made, k=k: ran.append((config, k)) for k in range(3)}
    out = stream()
    times = warm_up("hard", out, groups=groups)
    assert ran == [("hard", 0), ("hard", 1), ("hard", 2)] and list(times) == list(groups)
    text = out.getvalue()
    lines = [line for line in re.split(r"[\r\n]", text) if line.startswith("  group")]
    assert [line.split()[1] for line in lines] == ["0", "1", "2"]
    if stream is _Terminal:
        assert "group/s" in text  # the bar, redrawn in place
    else:
        _clean(text)
        assert text.splitlines() == lines
    quiet = stream()
    warm_up("hard", quiet, lines=False, groups=groups)
    assert "  group" not in quiet.getvalue()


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
