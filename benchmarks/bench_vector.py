"""Whether the hot kernels of the fused step run in the CPU's vector registers: counts of the
vector registers (``zmm``: 512 bits, AVX-512; ``ymm``: 256 bits, AVX2; ``xmm``: 128 bits,
also scalar floating point) in the assembly Numba emits for each, and of the packed double
operations in its LLVM IR (``<8 x double>``, ``<4 x double>``).

Run ``python benchmarks/bench_vector.py``.  The kernels are compiled afresh in a temporary
cache folder in a child process (Numba shows no assembly for code it loaded from its cache),
for the types of a residual-mode ``paper_8quad`` step at ``--copies`` environments, and the
counts go to ``benchmarks/results/<machine>/vector.json`` with the CPU (``common.cpu_info``).
A kernel that is vectorised shows ``zmm`` (or ``ymm`` on an AVX2 machine) and packed
operations; a scalar one only ``xmm``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_info, write_result

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, re, sys
import numpy as np
from cotransport_env.config import load_config
from cotransport_env.envs import step
from cotransport_env.envs.task import TransportTask
from cotransport_env.sim import record

B = int(sys.argv[1])
cfg = load_config("paper_8quad", action_mode="residual", max_steps=100)
task = TransportTask(cfg, B)
task.reset([np.random.default_rng(k) for k in range(B)])
task.step(np.zeros((B, cfg.attachments.num_quadrotors, 4)))
out = {}
for kernel in (step._controller_envs, record.advance_chunk, record.observe_chunk,
               record.tracking_chunk, step.task_chunk):
    if not kernel.signatures:
        continue
    sig = kernel.signatures[0]
    asm, ir = kernel.inspect_asm(sig), kernel.inspect_llvm(sig)
    out[kernel.__name__] = {
        "zmm": len(re.findall(r"%?\bzmm\d+", asm)), "ymm": len(re.findall(r"%?\bymm\d+", asm)),
        "xmm": len(re.findall(r"%?\bxmm\d+", asm)),
        "ir_8x_double": ir.count("<8 x double>"), "ir_4x_double": ir.count("<4 x double>"),
        "asm_lines": asm.count("\n")}
print("RESULT " + json.dumps(out))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copies", type=int, default=1024, help="environments of the step")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "XDG_CACHE_HOME": cache,
               "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        run = subprocess.run([sys.executable, "-c", CHILD, str(args.copies)], cwd=ROOT,
                             env=env, capture_output=True, text=True, check=True)
    line = next(x for x in run.stdout.splitlines() if x.startswith("RESULT "))
    counts = json.loads(line.removeprefix("RESULT "))
    cpu = cpu_info()
    print(f"CPU: {cpu['model']} ({cpu['vector']}; LLVM {cpu['llvm_cpu']})")
    print(f"{'kernel':<18} {'zmm':>6} {'ymm':>6} {'xmm':>6} {'<8 x double>':>13} "
          f"{'<4 x double>':>13}")
    for name, c in counts.items():
        print(f"{name:<18} {c['zmm']:6d} {c['ymm']:6d} {c['xmm']:6d} {c['ir_8x_double']:13d} "
              f"{c['ir_4x_double']:13d}")
    path = write_result("vector", {"copies": args.copies, "kernels": counts}, per_machine=True)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
