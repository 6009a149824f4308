"""The reproduction's flight figures: error bands over seeds, and a course with snapshots.

- :func:`error_bands` and :func:`plot_bands` (Figs. 9 and 11): ``|e_p|`` (m) and ``|e_R|``
  (-) of eq. (9) over many seeds, as the mean and the 10-90 % band at every control step.  A
  step after a termination counts as the ``metrics`` module counts it (the scenario's
  ``env.tube_radius`` and ``metrics.ATT_ERROR_MAX``), so that a crash never narrows a band.
- :func:`snapshot_recorder` and :func:`plot_course` (Fig. 10): the boxes, the reference, the
  flown paths and the assembly (payload ring and each robot's rotor arms) drawn at a few
  instants of one flight.

Frames: inertial, z down; plots show altitude ``-z`` up (``envs.render.FLIP``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cotransport_env.envs.render import FLIP, draw_assembly, draw_boxes
from cotransport_env.files import save_figure
from cotransport_env.metrics import ATT_ERROR_MAX, count_crashes
from cotransport_env.physics.geometry import rotor_geometry
from cotransport_env.rollout import Episodes

BAND = (10.0, 90.0)  # percentiles of the band


@dataclass(frozen=True)
class Band:
    """Mean and percentile band of a per-step error over K episodes.

    Attributes:
        time: (T,) s after each control step.
        mean, low, high: (T,) the mean and the :data:`BAND` percentiles over the episodes.
        episodes: K; terminated: how many of them ended early (counted as above).
    """

    time: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    episodes: int
    terminated: int


def band(time: np.ndarray, values: np.ndarray, terminated: int = 0) -> Band:
    """:class:`Band` of ``values`` (K, T), finite, over its first axis."""
    values = np.asarray(values, float)
    if values.ndim != 2 or not np.all(np.isfinite(values)):
        raise ValueError(f"values must be a finite (K, T) array, got shape {values.shape}")
    low, high = np.percentile(values, BAND, axis=0)
    return Band(np.asarray(time, float), values.mean(axis=0), low, high, len(values),
                int(terminated))


def error_bands(ep: Episodes) -> dict[str, Band]:
    """``{"pos_error": Band (m), "att_error": Band (-)}`` of a run's episodes, every step of the
    horizon counted (module docstring)."""
    out = {}
    for name, crash in (("pos_error", ep.tube_radius), ("att_error", ATT_ERROR_MAX)):
        values = count_crashes(getattr(ep, name), ep.steps, ep.terminated, crash, name)
        out[name] = band(ep.time, values, int(ep.terminated.sum()))
    return out


def plot_bands(panels: Sequence[Mapping[str, dict[str, Band]]], path: Path, title: str) -> Path:
    """One column per panel (``{label: error_bands(...)}``), rows ``|e_p|`` and ``|e_R|``, log
    scale, each label as its mean (line) and 10-90 % band (shaded); writes ``path``."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, len(panels), figsize=(5.5 * len(panels), 5.5), sharex=True,
                           sharey="row", squeeze=False)
    colours = iter(plt.rcParams["axes.prop_cycle"].by_key()["color"])
    for col, panel in enumerate(panels):
        for label, bands in panel.items():
            colour = next(colours)
            for row, name in enumerate(("pos_error", "att_error")):
                b = bands[name]
                a = ax[row, col]
                a.fill_between(b.time, np.maximum(b.low, 1e-6), np.maximum(b.high, 1e-6),
                               color=colour, alpha=0.25, lw=0)
                a.semilogy(b.time, np.maximum(b.mean, 1e-6), color=colour, lw=1.2,
                           label=f"{label}: mean, {BAND[0]:.0f}-{BAND[1]:.0f} % of "
                                 f"{b.episodes} seeds")
        ax[0, col].legend(fontsize=7, loc="upper right")
        ax[1, col].set_xlabel("time (s)")
    ax[0, 0].set_ylabel("|e_p| (m)")
    ax[1, 0].set_ylabel("|e_R|")
    for a in ax.flat:
        a.grid(alpha=0.3, which="both")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


@dataclass(frozen=True)
class Snapshot:
    """The assembly of episode 0 at one instant (inertial, z down, m).

    Attributes:
        time: s.  position: (3,) payload centre.  rotation: (3, 3) body to inertial.
        attach: (N, 3) attachment points in the body frame.
    """

    time: float
    position: np.ndarray
    rotation: np.ndarray
    attach: np.ndarray


def snapshot_recorder(times: Sequence[float], dt: float) -> tuple[Callable, list[Snapshot]]:
    """An ``on_step`` callback for :func:`~cotransport_env.rollout.run_episodes` that keeps a
    :class:`Snapshot` of episode 0 at the control steps nearest ``times`` (s; step ``t`` ends
    at ``(t + 1) dt``), and the list it fills."""
    steps = {max(int(round(s / dt)) - 1, 0) for s in times}
    shots: list[Snapshot] = []

    def on_step(task: object, t: int) -> None:
        if t in steps:
            sim = task.sim
            d, alpha = sim.episode.d[0], sim.episode.alpha[0]
            attach = np.stack([d * np.cos(alpha), d * np.sin(alpha), np.zeros_like(d)], -1)
            shots.append(Snapshot((t + 1) * dt, sim.state.position[0].copy(),
                                  sim.state.rotation[0].copy(), attach))

    return on_step, shots


def plot_course(corners: np.ndarray, reference: np.ndarray, flown: Mapping[str, np.ndarray],
                shots: Sequence[Snapshot], rotor_layout: str, moment_arm: float, path: Path,
                title: str) -> Path:
    """The boxes (K, 2, 3), the reference (T, 3), flown paths ``{label: (K', T, 3)}`` (NaN
    after a termination) and the assembly at each snapshot, in 3D; writes ``path``."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 5.5))
    ax = fig.add_subplot(projection="3d")
    draw_boxes(ax, corners)
    ax.plot(*(reference * FLIP).T, "--", color="0.3", lw=1, label="reference")
    for (label, paths), colour, width in zip(flown.items(), ("tab:blue", "tab:orange"),
                                             (2.0, 0.7), strict=False):
        for k, p in enumerate(paths):
            ax.plot(*(p * FLIP).T, color=colour, lw=width, label=label if k == 0 else None)
    xy, _ = rotor_geometry(rotor_layout, moment_arm)
    rotors = np.c_[xy, np.zeros(len(xy))]
    for s in shots:
        draw_assembly(ax, s.attach, s.position, s.rotation, rotors, "k")
    lo = np.minimum(reference.min(0), corners.reshape(-1, 3).min(0)) if len(corners) else \
        reference.min(0)
    hi = np.maximum(reference.max(0), corners.reshape(-1, 3).max(0)) if len(corners) else \
        reference.max(0)
    span = (hi - lo) * FLIP
    ax.set_xlim(lo[0] - 0.5, hi[0] + 0.5)
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0.0, -lo[2])
    ax.set_box_aspect(np.abs(span) + 1.0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("altitude (m)")
    ax.view_init(elev=30, azim=-62)
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(title)
    save_figure(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
