"""The reproduction's flights of Figs. 8-11 and their figures: error bands, snapshots.

:func:`course_flights` flies the Fig. 10 course (:data:`COURSE`) over many seeds, nominally
and under Fig. 9's and Fig. 11's conditions, with the paper's controller and any ``peers``
(policy factories handed in by the caller: the package never imports ``baselines``, so
``train.reproduce`` passes the tuned integral and the learned residual); :func:`course_figures`
draws them.  The pieces:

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

import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cotransport_env.config import Config, load_config, with_overrides
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.demo import plot as demo_plot
from cotransport_env.envs.render import FLIP, draw_assembly, draw_boxes
from cotransport_env.files import save_figure
from cotransport_env.metrics import ATT_ERROR_MAX, count_crashes
from cotransport_env.physics.geometry import rotor_geometry
from cotransport_env.planning import obstacles as ob
from cotransport_env.rollout import Episodes, run_episodes, trace
from cotransport_env.trajectory.references import waypoint_course

BAND = (10.0, 90.0)  # percentiles of the band
COURSE = "maneuvers"  # the Fig. 10 course: cotransport_env/data/configs/maneuvers.yaml
PAPER = "paper's controller"
SNAPSHOTS = 7  # assembly snapshots along the nominal flight in Fig. 10

PolicyFactory = Callable[[Config], object]
"""A scenario config -> a policy of the runner's convention (``rollout`` module docstring)."""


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


def _robust_sections(cfg: Config, full: bool) -> Config:
    """``cfg`` with paper_robust's attachment errors (and, if ``full``, noise and the initial
    error)."""
    r = load_config("paper_robust")
    over = {"attachments": r.attachments}
    if full:
        over |= {"noise": r.noise, "initial": r.initial}
    return with_overrides(cfg, **over)


def fly_with_clearance(cfg: Config, policy: object, seeds: list[int], steps: int | None = None,
                       on_step: Callable | None = None) -> tuple[Episodes, np.ndarray]:
    """Episodes (recorded) of ``policy`` and the clearance (m) of the true, tilted assembly
    disc to the scenario's boxes after every step, shape (T, len(seeds)) (NaN once ended);
    ``on_step`` is called after the clearance, as in ``run_episodes``."""
    R, h = ob.assembly_disc(cfg)
    boxes, clear = ob.config_corners(cfg), []

    def watch(task: object, t: int) -> None:
        s = task.sim.state
        clear.append(ob.disc_clearance(s.position, boxes, R, h, rotations=s.rotation))
        if on_step is not None:
            on_step(task, t)

    ep = run_episodes(cfg, policy, seeds, steps, record=True, on_step=watch)
    clear = np.array(clear)
    clear[np.arange(len(clear))[:, None] >= ep.steps[None, :]] = np.nan
    return ep, clear


def course_flights(seeds: list[int], steps: int | None,
                   peers: Mapping[str, PolicyFactory]) -> dict:
    """The Fig. 10 course (:data:`COURSE`) flown over ``seeds``: nominal by the paper's
    controller (with :data:`SNAPSHOTS` snapshots of seed ``seeds[0]``), and under Fig. 9's
    (attachment errors) and Fig. 11's (paper_robust) conditions by the controller and every
    peer.  Returns ``{conditions: {policy: row}}``, each row with the episodes, the
    clearance summary and the error bands, and ``"snapshots"``."""
    if PAPER in peers:
        raise ValueError(f"peers: the label {PAPER!r} is the paper's controller's; name the "
                         "peer otherwise")
    base = load_config(COURSE)
    policies = {PAPER: DistributedWrenchController.from_config, **peers}
    runs = {"nominal": (base, {PAPER: policies[PAPER]}),
            "fig9 5 cm attachment errors": (_robust_sections(base, False), policies),
            "fig11 paper_robust": (_robust_sections(base, True), policies)}
    dt = base.sim.control_dt
    flown = min(waypoint_course(COURSE).duration, dt * (steps or base.sim.max_steps))
    record, shots = snapshot_recorder(np.linspace(0.0, flown, SNAPSHOTS), dt)
    out: dict = {}
    for name, (cfg, factories) in runs.items():
        out[name] = {}
        for label, factory in factories.items():
            ep, clear = fly_with_clearance(cfg, factory(cfg), seeds, steps,
                                           record if name == "nominal" else None)
            m = np.nanmin(clear, axis=0)
            score = ep.metrics()
            out[name][label] = {
                "episodes": ep, "bands": error_bands(ep), "seeds": len(seeds),
                "collision_free": int(np.sum(ep.reason == "")),
                "collisions": int(np.sum(ep.reason == "collision")),
                "min_clearance_m": float(m.min()), "median_min_clearance_m": float(np.median(m)),
                "rms_position_error_m": float(np.mean(score["rms_pos"])),
                "ss_rms_position_error_m": float(np.mean(score["ss_rms_pos"])),
                "max_position_error_m": float(np.max(score["max_pos"])),
                "max_attitude_error": float(np.nanmax(ep.att_error)),
                "allocation_fallbacks": int(np.nansum(ep.fallbacks)),
                "disc_radius_m": ob.assembly_disc(cfg)[0]}
    out["snapshots"], out["cfg"] = shots, base
    return out


def course_figures(flights: dict, out: Path) -> list[Path]:
    """Figs. 8 (seed 0, nominal), 9 and 11 (bands; a second panel for the peers) and 10 of
    :func:`course_flights` into ``out``; returns their paths."""
    nominal = flights["nominal"][PAPER]["episodes"]
    with tempfile.TemporaryDirectory() as folder:  # keep the one figure the paper has
        made = demo_plot(trace(nominal), Path(folder), f"Fig. 10 course ({COURSE})")
        paths = [Path(shutil.move(made[0], out / "fig8_tracking.png"))]
    for name, file, title in (
            ("fig9 5 cm attachment errors", "fig9_errors.png", "Fig. 9: 5 cm attachment errors"),
            ("fig11 paper_robust", "fig11_errors.png",
             "Fig. 11: attachment errors, sensor noise and an initial error (paper_robust)")):
        rows = flights[name]
        panels = [{PAPER: rows[PAPER]["bands"]}]
        if len(rows) > 1:
            panels.append({k: v["bands"] for k, v in rows.items() if k != PAPER})
        paths.append(plot_bands(panels, out / file, f"{title}, the Fig. 10 course"))
    cfg, robust = flights["cfg"], flights["fig11 paper_robust"][PAPER]["episodes"]
    q = cfg.quadrotor
    paths.append(plot_course(
        ob.config_corners(cfg), waypoint_course(COURSE).evaluate(
            np.linspace(0.0, waypoint_course(COURSE).duration, 2000)),
        {"flown, nominal": nominal.position[:1], "flown, paper_robust": robust.position[:5]},
        flights["snapshots"], q.rotor_layout, q.moment_arm, out / "fig10_course.png",
        "Fig. 10: over a wall, under a wall, around a pillar (snapshots of the nominal "
        "flight)"))
    return paths
