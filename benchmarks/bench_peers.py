"""Side by side with peer simulators at scale, in one process, interleaved windows, on one
thread each and on all threads each.

Run ``python benchmarks/bench_peers.py`` after ``pip install -c constraints.txt -e ".[bench]"``
(VMAS; absent peers are skipped).  Each window runs every entry for a fixed number of steps
in turn, so the machine's load falls on all of them alike; the table gives medians over
windows of agent-steps per second and, per entry, the median over windows of its ratio to the
VMAS run of the same window with the same number of threads.  A peer whose step is torch
operations over the whole batch runs on the CPU's vector units, so the ratios depend on the
CPU: the results name it (``lscpu`` model, its widest vector unit, LLVM's CPU name and
features, torch's CPU capability) and go to ``benchmarks/results/<machine>/peers.json``, one
folder per kind of machine (``common.machine_key``), so figures of two machines never mix.

Entries (all at ``--copies`` environments of 8 agents), each on ``T`` threads, once with
``T = 1`` and once with ``T`` = all (``numba.config.NUMBA_NUM_THREADS``; torch and Numba
threads alike):

- ``vmas_transport/T``: VMAS ``transport`` scenario, 8 agents, CPU, zero actions.
- ``ours_task/T``: ``TransportTask`` in residual mode (the distributed controller in the loop:
  SE(3) and allocation per robot, 5 RK4 substeps of a 3D rigid body), zero residual.
- ``ours_sb3_vec/T``: the SB3 VecEnv view (what PPO sees).
- ``vmas_torchrl/T``: VMAS ``transport`` through TorchRL's ``VmasEnv`` (8 agents, one group),
  ``step_and_maybe_reset`` of zero actions, as TorchRL's collectors step it.
- ``ours_torchrl/T``: ``cotransport_env.integrations.torchrl.CoTransportTorchEnv`` (residual
  mode), stepped the same way; its ratio is to ``vmas_torchrl/T``.
- ``dict_floor``: a dict-only ParallelEnv step of 8 agents (no physics; a B = 1 reference).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import DictFloor
from common import cpu_info, write_result

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.envs.task import TransportTask

AGENTS = 8


def set_threads(threads: int) -> None:
    """``threads`` for Numba's parallel loops and for torch (when imported)."""
    numba.set_num_threads(threads)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)


def vmas_entry(copies: int, threads: int):
    try:
        import torch
        import vmas
    except ImportError:
        return None
    env = vmas.make_env("transport", num_envs=copies, device="cpu", n_agents=AGENTS,
                        continuous_actions=True, seed=0)
    env.reset()
    acts = [torch.zeros(copies, 2) for _ in range(AGENTS)]
    return lambda: (set_threads(threads), env.step(acts))


def torchrl_step(env, threads: int):
    """``step_and_maybe_reset`` of zero actions, the collectors' call."""
    td = env.reset()
    zero = env.full_action_spec.zero()
    state = {"td": td}

    def step() -> None:
        set_threads(threads)
        td = state["td"].update(zero)
        _, state["td"] = env.step_and_maybe_reset(td)
    return step


def vmas_torchrl_entry(copies: int, threads: int):
    try:
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return None
    try:
        env = VmasEnv("transport", num_envs=copies, device="cpu", n_agents=AGENTS,
                      continuous_actions=True, seed=0)
    except ImportError:  # vmas absent
        return None
    return torchrl_step(env, threads)


def ours_torchrl_entry(copies: int, threads: int):
    try:
        from cotransport_env.integrations.torchrl import CoTransportTorchEnv
    except ImportError:
        return None
    env = CoTransportTorchEnv(copies, "paper_8quad", seed=0, action_mode="residual",
                              max_steps=100_000)
    return torchrl_step(env, threads)


def task_entry(copies: int, threads: int):
    cfg = load_config("paper_8quad", action_mode="residual", max_steps=100_000)
    task = TransportTask(cfg, copies)
    task.reset([np.random.default_rng(k) for k in range(copies)])
    zero = np.zeros((copies, AGENTS, 4))
    return lambda: (set_threads(threads), task.step(zero))


def vec_entry(copies: int, threads: int):
    venv = cotransport_env.make_sb3_vec_env(num_envs=copies, config="paper_8quad",
                                            action_mode="residual", max_steps=100_000)
    venv.seed(0)
    venv.reset()
    zero = np.zeros((venv.num_envs, 4), np.float32)
    return lambda: (set_threads(threads), venv.step(zero))


PEER_OF = {"ours_task": "vmas_transport", "ours_sb3_vec": "vmas_transport",
           "ours_torchrl": "vmas_torchrl"}
"""Each of our entries and the peer entry its ratio is taken to (same thread count)."""


def torch_capability() -> str | None:
    """torch's CPU capability (``AVX512``, ``AVX2``, ...): the kernels VMAS's steps run."""
    try:
        import torch
    except ImportError:
        return None
    return torch.backends.cpu.get_cpu_capability()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copies", type=int, default=1024, help="environments per entry")
    p.add_argument("--windows", type=int, default=5, help="interleaved measurement windows")
    p.add_argument("--steps", type=int, default=20, help="steps per entry per window")
    args = p.parse_args()
    all_threads = numba.config.NUMBA_NUM_THREADS
    makers = {"vmas_transport": vmas_entry, "ours_task": task_entry, "ours_sb3_vec": vec_entry,
              "vmas_torchrl": vmas_torchrl_entry, "ours_torchrl": ours_torchrl_entry}
    thread_counts = sorted({1, all_threads})
    entries = {f"{name}/{t}": make(args.copies, t)
               for t in thread_counts for name, make in makers.items()}
    entries = {k: v for k, v in entries.items() if v is not None}
    floor = DictFloor(AGENTS)
    zero = {a: np.zeros(4, np.float32) for a in floor.agents}
    entries["dict_floor"] = lambda: (set_threads(1), floor.step(zero))
    agents = {k: (AGENTS if k == "dict_floor" else AGENTS * args.copies) for k in entries}
    for fn in entries.values():  # warm up: compile, first allocations
        fn()
        fn()
    load_before = os.getloadavg()
    rates: dict[str, list[float]] = {k: [] for k in entries}
    for _ in range(args.windows):
        for name, fn in entries.items():
            n = args.steps * (200 if name == "dict_floor" else 1)
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            rates[name].append(agents[name] * n / (time.perf_counter() - t0))
    med = {k: float(np.median(v)) for k, v in rates.items()}
    # Per window, each entry against its peer's run next to it in time: on a machine shared
    # with other jobs the load moves between windows, and this ratio follows it less.
    ratios = {}
    for k in rates:
        name, _, t = k.partition("/")
        peer = f"{PEER_OF.get(name)}/{t}"
        if peer in rates:
            ratios[k] = {"peer": peer,
                         "median_of_window_ratios": float(np.median(np.divide(rates[k],
                                                                              rates[peer]))),
                         "ratio_of_medians": med[k] / med[peer]}
    cpu = cpu_info()
    print(f"CPU: {cpu['model']} ({cpu['vector']}; LLVM {cpu['llvm_cpu']}; torch "
          f"{torch_capability()}), {cpu['cores']} cores; load before {load_before}, after "
          f"{os.getloadavg()}")
    print(f"{'entry':<20} {'agent-steps/s':>15} {'peer':>18} {'x peer':>8} {'x peer/window':>14}")
    for k, v in med.items():
        r = ratios.get(k)
        peer, a, b = (r["peer"], r["ratio_of_medians"], r["median_of_window_ratios"]) if r \
            else ("", float("nan"), float("nan"))
        print(f"{k:<20} {v:15,.0f} {peer:>18} {a:8.2f} {b:14.2f}")
    path = write_result("peers", {"copies": args.copies, "windows": args.windows,
                                  "steps_per_window": args.steps,
                                  "thread_counts": thread_counts,
                                  "torch_cpu_capability": torch_capability(),
                                  "median_agent_steps_per_s": med, "ratios": ratios,
                                  "windows_agent_steps_per_s": rates,
                                  "load_average_before": load_before,
                                  "load_average_after": os.getloadavg(),
                                  "platform": {"python": platform.python_version(),
                                               "cpus": os.cpu_count(),
                                               "machine": platform.machine()}},
                        per_machine=True)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
