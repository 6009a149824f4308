"""Side by side with peer simulators at scale, in one process, interleaved windows.

Run ``python benchmarks/bench_peers.py`` after ``pip install -c constraints.txt -e ".[bench]"``
(VMAS; absent peers are skipped).  Each window runs every entry for a fixed number of steps
in turn, so the machine's load falls on all of them alike; the table gives medians over
windows of agent-steps per second and, per entry, the median over windows of its ratio to the
VMAS run of the same window; it writes ``benchmarks/results/peers.json``.

Entries (all at ``--copies`` environments of 8 agents, torch with one thread):

- ``vmas_transport``: VMAS ``transport`` scenario, 8 agents, CPU, zero actions.
- ``ours_task_1thread``: ``TransportTask`` in residual mode (the distributed controller in the
  loop: SE(3) and allocation per robot, 5 RK4 substeps of a 3D rigid body), zero residual, with
  Numba on one thread.
- ``ours_task_all``: the same on all Numba threads (``numba.get_num_threads()``).
- ``ours_sb3_vec``: the SB3 VecEnv view (what PPO sees), all threads.
- ``dict_floor``: a dict-only ParallelEnv step of 8 agents (no physics; a B = 1 reference).
- ``vmas_torchrl``: VMAS ``transport`` through TorchRL's ``VmasEnv`` (8 agents, one group),
  ``step_and_maybe_reset`` of zero actions, as TorchRL's collectors step it.
- ``ours_torchrl_1thread``, ``ours_torchrl``: ``cotransport_env.integrations.torchrl.
  CoTransportTorchEnv`` (residual mode) on one and on all Numba threads, stepped the same way;
  the printed ``x VmasEnv`` lines are medians over windows of the ratio to ``vmas_torchrl``.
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
from bench_speed import DictFloor  # noqa: E402
from common import write_result  # noqa: E402

import cotransport_env  # noqa: E402
from cotransport_env.config import load_config  # noqa: E402
from cotransport_env.envs.task import TransportTask  # noqa: E402

AGENTS = 8


def vmas_entry(copies: int):  # noqa: ANN201 (a step closure or None)
    try:
        import torch
        import vmas
    except ImportError:
        return None
    torch.set_num_threads(1)
    env = vmas.make_env("transport", num_envs=copies, device="cpu", n_agents=AGENTS,
                        continuous_actions=True, seed=0)
    env.reset()
    acts = [torch.zeros(copies, 2) for _ in range(AGENTS)]
    return lambda: env.step(acts)


def torchrl_step(env):  # noqa: ANN201 (a step closure)
    """``step_and_maybe_reset`` of zero actions, the collectors' call."""
    import torch

    td = env.reset()
    zero = env.full_action_spec.zero()
    state = {"td": td}

    def step() -> None:
        torch.set_num_threads(1)
        td = state["td"].update(zero)
        _, state["td"] = env.step_and_maybe_reset(td)
    return step


def vmas_torchrl_entry(copies: int):  # noqa: ANN201
    try:
        from torchrl.envs.libs.vmas import VmasEnv
    except ImportError:
        return None
    try:
        env = VmasEnv("transport", num_envs=copies, device="cpu", n_agents=AGENTS,
                      continuous_actions=True, seed=0)
    except ImportError:  # vmas absent
        return None
    return torchrl_step(env)


def ours_torchrl_entry(copies: int, threads: int):  # noqa: ANN201
    try:
        from cotransport_env.integrations.torchrl import CoTransportTorchEnv
    except ImportError:
        return None
    env = CoTransportTorchEnv(copies, "paper_8quad", seed=0, action_mode="residual",
                              max_steps=100_000)
    step = torchrl_step(env)
    return lambda: (numba.set_num_threads(threads), step())


def task_entry(copies: int, threads: int):  # noqa: ANN201
    cfg = load_config("paper_8quad", action_mode="residual", max_steps=100_000)
    task = TransportTask(cfg, copies)
    task.reset([np.random.default_rng(k) for k in range(copies)])
    zero = np.zeros((copies, AGENTS, 4))

    def step() -> None:
        numba.set_num_threads(threads)
        task.step(zero)
    return step


def vec_entry(copies: int):  # noqa: ANN201
    venv = cotransport_env.make_sb3_vec_env(num_envs=copies, config="paper_8quad",
                                            action_mode="residual", max_steps=100_000)
    venv.seed(0)
    venv.reset()
    zero = np.zeros((venv.num_envs, 4), np.float32)
    return lambda: (numba.set_num_threads(numba.config.NUMBA_NUM_THREADS), venv.step(zero))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copies", type=int, default=1024, help="environments per entry")
    p.add_argument("--windows", type=int, default=5, help="interleaved measurement windows")
    p.add_argument("--steps", type=int, default=20, help="steps per entry per window")
    args = p.parse_args()
    all_threads = numba.config.NUMBA_NUM_THREADS
    entries = {"vmas_transport": vmas_entry(args.copies),
               "ours_task_1thread": task_entry(args.copies, 1),
               "ours_task_all": task_entry(args.copies, all_threads),
               "ours_sb3_vec": vec_entry(args.copies),
               "vmas_torchrl": vmas_torchrl_entry(args.copies),
               "ours_torchrl_1thread": ours_torchrl_entry(args.copies, 1),
               "ours_torchrl": ours_torchrl_entry(args.copies, all_threads)}
    entries = {k: v for k, v in entries.items() if v is not None}
    floor = DictFloor(AGENTS)
    zero = {a: np.zeros(4, np.float32) for a in floor.agents}
    entries["dict_floor"] = lambda: floor.step(zero)
    agents = {k: (AGENTS if k == "dict_floor" else AGENTS * args.copies) for k in entries}
    for fn in entries.values():  # warm up: compile, first allocations
        fn()
        fn()
    rates: dict[str, list[float]] = {k: [] for k in entries}
    for _ in range(args.windows):
        for name, fn in entries.items():
            n = args.steps * (200 if name == "dict_floor" else 1)
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            rates[name].append(agents[name] * n / (time.perf_counter() - t0))
    med = {k: float(np.median(v)) for k, v in rates.items()}
    # Per window, each entry against the VMAS run next to it in time: on a machine shared
    # with other jobs the load moves between windows, and this ratio follows it less.
    per_window = {k: float(np.median(np.divide(v, rates["vmas_transport"])))
                  for k, v in rates.items()} if "vmas_transport" in rates else {}
    print(f"{'entry':<20} {'agent-steps/s':>15} {'x VMAS':>8} {'x VMAS/window':>14}")
    for k, v in med.items():
        ratio = v / med["vmas_transport"] if "vmas_transport" in med else float("nan")
        print(f"{k:<20} {v:15,.0f} {ratio:8.2f} {per_window.get(k, float('nan')):14.2f}")
    torchrl_ratio = {}
    for k in ("ours_torchrl_1thread", "ours_torchrl"):
        if {"vmas_torchrl", k} <= rates.keys():
            torchrl_ratio[k] = float(np.median(np.divide(rates[k], rates["vmas_torchrl"])))
            print(f"{k} x VmasEnv (median of window ratios): {torchrl_ratio[k]:.2f}")
    write_result("peers", {"copies": args.copies, "windows": args.windows,
                           "median_of_window_ratios_to_vmas_torchrl": torchrl_ratio,
                           "numba_threads": all_threads, "median_agent_steps_per_s": med,
                           "windows_agent_steps_per_s": rates,
                           "median_of_window_ratios_to_vmas": per_window,
                           "load_average": os.getloadavg(),
                           "platform": {"python": platform.python_version(),
                                        "cpus": os.cpu_count(), "machine": platform.machine()}})


if __name__ == "__main__":
    main()
