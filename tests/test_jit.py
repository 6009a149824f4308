"""The compilation layer: a cache that cannot go stale, a working import when the cache folder
is not writable, and the same code run as plain Python under ``NUMBA_DISABLE_JIT=1``."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import cotransport_env
from cotransport_env import jit

ROOT = Path(__file__).resolve().parents[1]

# Three steps of the residual-mode env with noise, and an allocation batch with infeasible rows.
PROBE = """
import json, numpy as np
import cotransport_env
from cotransport_env.control.allocation import allocate
env = cotransport_env.parallel_env("paper_robust", action_mode="residual")
obs, _ = env.reset(seed=4)
a = {k: np.full(4, 0.3, np.float32) for k in env.agents}
for _ in range(3):
    obs, rew, *_ = env.step(a)
rng = np.random.default_rng(0)
w = np.column_stack([rng.uniform(1, 3.5, 40), rng.normal(0, 0.3, (40, 2)), rng.normal(0, 0.05, 40)])
res = allocate(w, rng.uniform(0.2, 1, 40), rng.uniform(-3, 3, 40), 0.1414, 0.02, 0.9)
print(json.dumps({"obs": np.stack(list(obs.values())).tolist(), "reward": rew["quad_0"],
                  "thrusts": res.thrusts.tolist(), "fallback": res.fallback.tolist(),
                  "compiled": hasattr(allocate.__globals__["allocation_kernel"], "overloads")}))
"""


def _run(env: dict) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env={**os.environ, **env},
                         capture_output=True, text=True, check=True)
    return {"result": json.loads(out.stdout.strip().splitlines()[-1]), "stderr": out.stderr}


def test_plain_python_run_gives_the_compiled_results():
    compiled = _run({})["result"]
    python = _run({"NUMBA_DISABLE_JIT": "1"})["result"]
    assert compiled["compiled"] and not python["compiled"]
    assert any(python["fallback"]), "the probe should exercise the fallback allocation"
    assert python["fallback"] == compiled["fallback"]
    np.testing.assert_allclose(python["thrusts"], compiled["thrusts"], atol=1e-12)
    np.testing.assert_allclose(python["obs"], compiled["obs"], atol=1e-5)  # float32
    assert abs(python["reward"] - compiled["reward"]) < 1e-9


def test_unwritable_cache_folder_falls_back_with_a_warning(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the cache folder should be")
    run = _run({"NUMBA_CACHE_DIR": str(blocker)})
    assert "is not writable" in run["stderr"] and str(blocker) in run["stderr"]
    assert len(run["result"]["thrusts"]) == 40


def test_cache_folder_is_named_by_the_sources(tmp_path):
    copy = tmp_path / "cotransport_env"
    shutil.copytree(jit.PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert jit.source_digest(copy) == jit.source_digest(jit.PACKAGE_DIR)
    callee = copy / "physics" / "so3.py"  # a file whose functions other files' kernels call
    callee.write_text(callee.read_text() + "\n# an edit\n")
    assert jit.source_digest(copy) != jit.source_digest(jit.PACKAGE_DIR)
    assert jit.CACHE_FOLDER.name == jit.source_digest()
    assert cotransport_env.__file__.startswith(str(jit.PACKAGE_DIR))


def test_import_leaves_the_process_environment_alone():
    """The package sets no environment variable (an OMP_WAIT_POLICY set at import reached
    PyTorch's OpenMP threads too and made SB3 PPO 2.3-2.7x slower)."""
    probe = ("import json, os; before = dict(os.environ); import cotransport_env; "
             "env = cotransport_env.parallel_env(); env.reset(seed=0); "
             "print(json.dumps(sorted(set(os.environ.items()) ^ set(before.items()))))")
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("OMP_", "NUMBA_THREAD"))}
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=clean, capture_output=True,
                         text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
