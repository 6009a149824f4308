"""Pictures and videos of a flight, GIFs through imageio.

``TransportRenderer`` (what ``render()`` uses) is the fast 2D rasteriser of ``envs.raster``
(``benchmarks/bench_render.py`` measures both, ``benchmarks/results/render.json``);
:class:`MatplotlibRenderer` draws the same scene with matplotlib 3D (Agg off-screen; an order
of magnitude slower), kept for figures that need matplotlib's axes.

The plot shows altitude up: the inertial frame is z down, so the vertical axis is ``-z``.
Drawn: the payload outline (the attachment polygon), each quadrotor as a cross of its rotor
arms coloured by its mean thrust (0 .. f_max), the reference path (dashed), the flown path and
the scenario's box obstacles (translucent grey, ``cfg.obstacles``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from cotransport_env.envs.raster import RasterRenderer
from cotransport_env.physics.geometry import rotor_geometry
from cotransport_env.planning.obstacles import config_corners

FLIP = np.array([1.0, 1.0, -1.0])  # inertial z down -> plot z up
# The six faces of a box as indices into its corners, corner j = (x_j&1, y_j&2, z_j&4).
BOX_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))


def box_faces(corners: np.ndarray) -> list[np.ndarray]:
    """The faces (4, 3) of boxes (K, 2, 3) (inertial, m) in plot coordinates (z up)."""
    faces = []
    for lo, hi in corners:
        pts = np.array([[(hi if j & m else lo)[a] for a, m in enumerate((1, 2, 4))]
                        for j in range(8)]) * FLIP
        faces += [pts[list(f)] for f in BOX_FACES]
    return faces


def draw_boxes(ax: object, corners: np.ndarray) -> None:
    """Translucent boxes (K, 2, 3) on a 3D axis."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if len(corners):
        ax.add_collection3d(Poly3DCollection(box_faces(corners), facecolor="0.5", alpha=0.25,
                                             edgecolor="0.3", linewidth=0.5))


def draw_assembly(ax: object, attach: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                  rotors: np.ndarray, colours: object = "k") -> None:
    """The assembly on a 3D axis: the payload outline (the attachment points (N, 3), body
    frame, joined in angle order) and each robot's two rotor arms (rotors (4, 3), body frame
    of the robot; rotors 0-1 and 2-3 are opposite), at ``position`` (3,) m and ``rotation``
    (3, 3) body to inertial.  ``colours``: one colour for all robots or one per robot."""
    world = (position + attach @ rotation.T) * FLIP
    order = np.argsort(np.arctan2(attach[:, 1], attach[:, 0]))
    ax.plot(*world[np.r_[order, order[:1]]].T, color="k", lw=2)
    per_robot = colours if isinstance(colours, (list, tuple)) else [colours] * len(attach)
    for a, colour in zip(attach, per_robot, strict=True):
        arms = (position + (a + rotors) @ rotation.T) * FLIP
        for pair in ((0, 1), (2, 3)):
            ax.plot(*arms[list(pair)].T, color=colour, lw=2)


TransportRenderer = RasterRenderer


class MatplotlibRenderer:
    """Draws one environment of a ``TransportSim`` (index ``env_index``).

    Args:
        sim: the simulator; its reference is sampled once for the path.
        human: show the figure in a window (``plt.pause``) instead of off-screen.
        size: image size in pixels (width, height).
    """

    def __init__(self, sim: object, human: bool = False, size: tuple[int, int] = (480, 480),
                 env_index: int = 0):
        import matplotlib

        if not human:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        self.sim, self.human, self.k = sim, human, env_index
        self.plt = plt
        dpi = 80
        self.fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        self.ax = self.fig.add_subplot(projection="3d")
        self.fig.subplots_adjust(left=0.0, right=0.92, bottom=0.04, top=0.93)
        t = np.linspace(0.0, sim.reference.duration, 400)
        self.path = sim.reference.sample(t).position * FLIP
        q = sim.cfg.quadrotor
        xy, _ = rotor_geometry(q.rotor_layout, q.moment_arm)
        self.rotors = np.c_[xy, np.zeros(len(xy))]  # (4, 3) m, body frame
        self.boxes = config_corners(sim.cfg)

    def draw(self, trail: np.ndarray) -> np.ndarray | None:
        """Draw the current state with the flown ``trail`` (T, 3) m (inertial); returns the
        RGB image (H, W, 3) uint8, or None in human mode."""
        ax, sim, k = self.ax, self.sim, self.k
        ax.cla()
        p, R = sim.state.position[k], sim.state.rotation[k]
        d, alpha = sim.episode.d[k], sim.episode.alpha[k]
        attach = np.stack([d * np.cos(alpha), d * np.sin(alpha), np.zeros_like(d)], -1)
        ax.plot(*self.path.T, "--", color="0.6", lw=1, label="reference")
        trail = np.asarray(trail).reshape(-1, 3) * FLIP
        ax.plot(*trail.T, color="tab:blue", lw=1.5, label="flown")
        draw_boxes(ax, self.boxes)
        cmap = self.plt.get_cmap("viridis")  # each robot by its mean thrust / f_max
        load = np.mean(sim.thrust[k], axis=-1) / sim.cfg.quadrotor.f_max
        draw_assembly(ax, attach, p, R, self.rotors, [cmap(float(v)) for v in np.clip(load, 0, 1)])
        c = p * FLIP
        span = max(1.0, float(np.ptp(self.path, axis=0).max()) / 2 + 0.5)
        mid = 0.5 * (self.path.max(0) + self.path.min(0))
        mid = np.where(np.all(np.isfinite(c)) & (np.abs(c - mid) < span).all(), mid, c)
        for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
            setter(m - span, m + span)
        self._axes_style()
        ax.set_title(f"t = {sim.time[k]:.2f} s")
        ax.legend(loc="upper left", fontsize=7)
        if self.human:
            self.plt.pause(1e-3)
            return None
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def _axes_style(self) -> None:
        """Three ticks per axis, small labels: the x and y labels meet at the front corner
        of the box and overlap at matplotlib's default of five to seven ticks."""
        from matplotlib.ticker import MaxNLocator

        ax = self.ax
        for axis, label in ((ax.xaxis, "x (m)"), (ax.yaxis, "y (m)"),
                            (ax.zaxis, "altitude -z (m)")):
            axis.set_major_locator(MaxNLocator(nbins=3))
            axis.set_label_text(label, fontsize=8)
        ax.tick_params(labelsize=7, pad=0)

    def close(self) -> None:
        """Close the figure."""
        self.plt.close(self.fig)


def record_episode(env: object, policy: Callable[[dict], dict], path: str | Path,
                   seed: int | None = None, max_frames: int = 200, every: int = 4,
                   fps: int = 25) -> int:
    """Fly one episode of a ``render_mode="rgb_array"`` parallel env and write a GIF (or MP4
    if the suffix says so and imageio's ffmpeg plugin is installed).

    Args:
        env: a ``CoTransportParallelEnv`` made with ``render_mode="rgb_array"``.
        policy: observations dict -> actions dict.
        path: output file.
        seed: reset seed.
        max_frames: stop after this many frames; every: render every ``every`` steps.
        fps: frames per second of the file.

    Returns:
        The number of frames written.
    """
    import imageio.v2 as imageio

    obs, _ = env.reset(seed=seed)
    frames, step = [env.render()], 0
    while env.agents and len(frames) < max_frames:
        obs, *_ = env.step(policy(obs))
        step += 1
        if step % every == 0:
            frames.append(env.render())
    path = Path(path)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)
    return len(frames)
