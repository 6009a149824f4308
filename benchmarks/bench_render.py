"""Frames per second of ``rgb_array`` rendering at 480 x 480: the 2D rasteriser
(``envs.raster.RasterRenderer``, what ``render()`` uses) against matplotlib 3D
(``envs.render.MatplotlibRenderer``, the renderer before it), interleaved.

Run ``python benchmarks/bench_render.py [--rounds 5] [--frames 10]``; prints, per renderer and
scenario, the median over rounds of frames per second of CPU time of this thread (one core;
``time.thread_time``, so other processes on a loaded machine do not count) and of wall time,
and writes ``benchmarks/results/render.json``.  Each round draws ``--frames`` frames with each
renderer in turn on the same flying state (a 1000-point flown trail), after one warm-up frame.
Scenarios: ``paper_8quad`` (8 robots, no boxes) and ``cluttered`` (8 robots, 3 boxes).
The goal of the issue: at least 50 frames/s on one core.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import cotransport_env
from cotransport_env.envs.raster import RasterRenderer
from cotransport_env.envs.render import MatplotlibRenderer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result

RENDERERS = {"raster": RasterRenderer, "matplotlib": MatplotlibRenderer}
SIZE = (480, 480)


def flying(config: str) -> tuple[object, np.ndarray]:
    """An env after 50 hover-thrust steps and a 1000-point trail along its reference."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = cotransport_env.parallel_env(config, action_mode="residual")
    env.reset(seed=0)
    for _ in range(50):
        env.step({a: np.zeros(4) for a in env.agents})
    ref = env.sim.reference
    trail = ref.sample(np.linspace(0.0, ref.duration, 1000)).position + 0.05
    return env, trail


def measure(renderer: object, trail: np.ndarray, frames: int) -> tuple[float, float]:
    """(frames/s of thread CPU time, frames/s of wall time) over ``frames`` draws."""
    c0, w0 = time.thread_time(), time.perf_counter()
    for _ in range(frames):
        img = renderer.draw(trail)
    c1, w1 = time.thread_time(), time.perf_counter()
    assert img.shape == (SIZE[1], SIZE[0], 3)
    return frames / max(c1 - c0, 1e-9), frames / (w1 - w0)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median over)")
    p.add_argument("--frames", type=int, default=10, help="frames per renderer and round")
    args = p.parse_args(argv)
    results = {}
    for config in ("paper_8quad", "cluttered"):
        env, trail = flying(config)
        renderers = {name: cls(env.sim, size=SIZE) for name, cls in RENDERERS.items()}
        for r in renderers.values():
            r.draw(trail)  # warm-up: fonts, figure, background
        samples = {name: [] for name in renderers}
        for _ in range(args.rounds):
            for name, r in renderers.items():
                samples[name].append(measure(r, trail, args.frames))
        for r in renderers.values():
            r.close()
        env.close()
        row = {}
        for name, s in samples.items():
            cpu, wall = np.median(np.array(s), axis=0)
            row[name] = {"cpu_fps": float(cpu), "wall_fps": float(wall)}
            print(f"{config:12s} {name:10s} {cpu:8.1f} frames/s (one core, CPU time)"
                  f" {wall:8.1f} frames/s (wall)", flush=True)
        row["speedup_cpu"] = row["raster"]["cpu_fps"] / row["matplotlib"]["cpu_fps"]
        print(f"{config:12s} raster / matplotlib: {row['speedup_cpu']:.1f}x", flush=True)
        results[config] = row
    out = {"size": list(SIZE), "rounds": args.rounds, "frames": args.frames, **results}
    print("wrote", write_result("render", out))
    return out


if __name__ == "__main__":
    main()
