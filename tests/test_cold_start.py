"""What a first run compiles (issue 22 item 4): only what the call needs.

A fresh process with an empty Numba cache builds ``parallel_env()``, resets and steps it once,
then lists every Numba dispatcher of the package that holds a compiled signature (empty: a
kernel loaded from the cache holds the code of its callees, which then show none).  The time
itself is measured by ``benchmarks/bench_cold_start.py``, not here."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = """
import json, sys
import numba
import numpy as np
import cotransport_env

env = cotransport_env.parallel_env("paper_8quad", action_mode={mode!r})
env.reset(seed=0)
env.step({{a: np.zeros(4, np.float32) for a in env.agents}})
out = {{}}
for name, module in list(sys.modules.items()):
    if name.startswith("cotransport_env"):
        for obj in vars(module).values():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.signatures \\
                    and obj.py_func.__module__ == name:
                out[name + "." + obj.py_func.__qualname__] = {{
                    "signatures": len(obj.signatures),
                    "parallel": bool(obj.targetoptions.get("parallel"))}}
print(json.dumps(out))
"""


CONTROLLER = ("cotransport_env.control.distributed", "cotransport_env.control.allocation",
              "cotransport_env.control.fallback", "cotransport_env.envs.step._controller")
"""Where the controller's kernels live (``control.se3`` also serves the reference)."""


def compiled(mode: str, cache: Path) -> dict:
    """``{dispatcher: {"signatures": n, "parallel": bool}}`` after a first step in ``mode``."""
    env = os.environ | {"PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", PROBE.format(mode=mode)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_a_first_step_compiles_only_what_it_needs(mode, tmp_path):
    got = compiled(mode, tmp_path)
    assert "cotransport_env.envs.step.task_chunk" in got  # the probe sees the step
    assert not [k for k, v in got.items() if v["parallel"]], got  # B = 1: no prange loop
    controller = sorted(k for k in got if k.startswith(CONTROLLER))
    if mode == "thrust":
        assert not controller, controller  # no residual path in thrust mode
        assert all(v["signatures"] == 1 for v in got.values()), got  # one signature each
    else:
        assert "cotransport_env.control.fallback.fallback_share" in controller, controller
