"""The one episode runner: K seeded episodes of a scenario flown in one batch by a policy.

Every consumer flies episodes through :func:`run_episodes`: the demo (``demo.py``), the
evaluation suite (``train/evaluate.py``), the GIF of ``train/evaluate.py`` (``record=True``),
training validation (``train/ppo_residual.py``) and the tests.

Policy calling convention (the project's documented one, ``cotransport_env.control.policy``):

1. ``policy.bind(sim)`` once after the batch is reset, if the policy has it (see below);
2. ``policy.reset()`` once before the first step, if the policy has it;
3. every step, with ``obs`` the (K, N, OBS_DIM) observations of all K episodes (robots in agent
   order, the same rows every step):

   - ``policy.thrusts_and_fallback(obs) -> (thrusts (K, N, 4) N, fallback (K, N) bool)`` if the
     policy has it (the baselines do; the fallback flags are counted);
   - else ``policy.act(obs) -> actions (K, N, 4)`` in thrust-mode units [-1, 1]; fallbacks are
     then unknown: counted as 0 and ``Episodes.fallbacks_known`` is False.

``bind`` is the privileged hook, for references that are not policies of the environment's
no-communication setting (``baselines.centralised``): ``sim`` is the batch's
:class:`~cotransport_env.sim.simulator.TransportSim` just after its reset, and the policy may
read its public record ``sim.data`` (:class:`~cotransport_env.sim.record.SimData`: true
attachments, mass, mixing) and ``sim.params`` (:class:`~cotransport_env.sim.record.SimParams`),
never write them.  A decentralised policy has no ``bind`` and never sees the simulator.

The batch runs in thrust mode (``env.action_mode`` is overridden), so episode ``k`` evolves as
it would alone in ``CoTransportParallelEnv(cfg)`` reset with seed ``seeds[k]``.  Episodes that
terminate keep being stepped (their records are NaN from the step after the termination on)
until all have ended or ``steps`` are flown.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cotransport_env import metrics
from cotransport_env.config import Config, with_overrides
from cotransport_env.config.schema import hover_thrust
from cotransport_env.envs.task import TransportTask
from cotransport_env.physics.so3 import euler_zyx
from cotransport_env.sim.broadcast import Trajectory

ThrustPolicy = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Observations (B, N, OBS_DIM) -> (rotor thrusts (B, N, 4) in N, fallback flags (B, N))."""


@dataclass(frozen=True)
class Episodes:
    """K episodes of T control steps, recorded after each step.

    Per-step arrays are NaN from the step after an episode's termination on (the terminating
    step itself is recorded).

    Attributes:
        seeds: (K,) int, episode seeds.
        time: (T,) s, time after each step (``control_dt * (1 .. T)``).
        pos_error: (K, T) m, true ``|e_p|``.
        att_error: (K, T) (-), ``|e_R|`` of eq. (9).
        effort: (K, T) N, RMS over robots and rotors of the applied thrust minus hover
            ``m g / 4N``.
        fallbacks: (K, T) robots whose allocation (14) fell back that step (0 if unknown).
        fallbacks_known: False when the policy gave no fallback flags (``act`` only).
        terminated: (K,) bool; reason: (K,) termination name or "" (``envs.outcome.TERMINATIONS``).
        steps: (K,) int, control steps flown before the end (T if not terminated).
        returns: (K,) the episode's return: the sum of the env's rewards over the steps flown
            (``envs.outcome``; thrust mode, whatever the policy).
        position, reference: (K, T, 3) m, true and desired position (inertial, z down), or None
            (only with ``record=True``).
        euler: (K, T, 3) rad, true ZYX Euler angles (phi, theta, psi), or None.
        wall_time: s spent in the loop.
        tube_radius: m, the scenario's ``env.tube_radius``: what each step after a termination
            counts in the position metrics (``metrics`` module docstring).
    """

    seeds: np.ndarray
    time: np.ndarray
    pos_error: np.ndarray
    att_error: np.ndarray
    effort: np.ndarray
    fallbacks: np.ndarray
    fallbacks_known: bool
    terminated: np.ndarray
    reason: np.ndarray
    steps: np.ndarray
    returns: np.ndarray
    position: np.ndarray | None
    reference: np.ndarray | None
    euler: np.ndarray | None
    wall_time: float
    tube_radius: float

    @property
    def success(self) -> np.ndarray:
        """(K,) float, 1.0 where the episode was not terminated."""
        return (~self.terminated).astype(float)

    @property
    def rms_pos(self) -> np.ndarray:
        """(K,) m, whole-episode RMS position error over the horizon, each step after a
        termination counted at ``tube_radius`` (``metrics.count_crashes``)."""
        return metrics.rms(metrics.count_crashes(self.pos_error, self.steps, self.terminated,
                                                 self.tube_radius, "pos_error"))

    def metrics(self, steady_fraction: float = 0.5, steady_start: float | None = None,
                settle_threshold: float = metrics.SETTLE_THRESHOLD) -> dict[str, np.ndarray]:
        """Per-episode metrics (``metrics.episode_metrics``, crashes counted), each (K,)."""
        return metrics.episode_metrics(
            self.time, self.pos_error, self.att_error, self.effort, self.fallbacks,
            self.terminated, self.steps, self.tube_radius, steady_fraction, steady_start,
            settle_threshold)


def _check(seeds: Sequence[int], steps: int | None) -> np.ndarray:
    seeds = np.asarray(list(seeds))
    if seeds.ndim != 1 or len(seeds) == 0:
        raise ValueError(f"seeds must be a non-empty list of integers, got {seeds.tolist()!r}")
    if not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0
               for s in seeds.tolist()):
        raise ValueError(f"seeds must be integers >= 0, got {seeds.tolist()!r}")
    if steps is not None and not (isinstance(steps, (int, np.integer)) and steps >= 1):
        raise ValueError(f"steps must be an integer >= 1 (or None for sim.max_steps), got "
                         f"{steps!r}")
    return seeds.astype(np.int64)


def run_episodes(cfg: Config, policy: object, seeds: Sequence[int], steps: int | None = None,
                 trajectory: Trajectory | None = None, record: bool = False,
                 on_step: Callable[[TransportTask, int], None] | None = None) -> Episodes:
    """Fly one episode per seed, all in one batched :class:`TransportTask` (thrust mode).

    Args:
        cfg: scenario; episode ``k`` draws from ``numpy.random.default_rng(seeds[k])``.
        policy: see the module docstring (``thrusts_and_fallback`` or ``act``, ``reset``,
            ``bind``).
        seeds: K episode seeds, integers >= 0.
        steps: control steps (default ``cfg.sim.max_steps``; more extends the episode).
        trajectory: follow this instead of ``cfg.reference``.
        record: also record position, reference and Euler angles (for plots and videos).
        on_step: called as ``on_step(task, t)`` after step ``t`` (0-based) while any episode
            flies, e.g. to render frames from ``task.sim``.
    """
    seeds = _check(seeds, steps)
    T = cfg.sim.max_steps if steps is None else int(steps)
    over = {"action_mode": "thrust"} | ({"max_steps": T} if T > cfg.sim.max_steps else {})
    cfg = with_overrides(cfg, **over)
    K, N, f_max = len(seeds), cfg.attachments.num_quadrotors, cfg.quadrotor.f_max
    task = TransportTask(cfg, K, trajectory)
    obs = task.reset([np.random.default_rng(int(s)) for s in seeds])
    if hasattr(policy, "bind"):
        policy.bind(task.sim)
    if hasattr(policy, "reset"):
        policy.reset()
    known = hasattr(policy, "thrusts_and_fallback")
    hover = hover_thrust(cfg)
    rec = {k: np.full((K, T), np.nan) for k in ("pos_error", "att_error", "effort", "fallbacks")}
    states = {k: np.full((K, T, 3), np.nan) for k in ("position", "reference", "euler")} \
        if record else {}
    alive, steps_flown, returns = np.ones(K, bool), np.full(K, T), np.zeros(K)
    reason = np.full(K, "", dtype=object)
    start = time.perf_counter()
    for t in range(T):
        if known:
            thrusts, fallback = policy.thrusts_and_fallback(obs)
            action = 2.0 * np.asarray(thrusts, float) / f_max - 1.0
            fallback = np.asarray(fallback).reshape(K, N)
        else:
            action, fallback = np.asarray(policy.act(obs), float), np.zeros((K, N), bool)
        res = task.step(action.reshape(K, N, 4))
        obs = res.obs
        a = alive
        returns[a] += res.reward[a]
        rec["pos_error"][a, t] = np.linalg.norm(res.e_p[a], axis=-1)
        rec["att_error"][a, t] = np.linalg.norm(res.e_R[a], axis=-1)
        rec["effort"][a, t] = np.sqrt(np.mean((res.thrust[a] - hover) ** 2, axis=(1, 2)))
        rec["fallbacks"][a, t] = np.sum(fallback[a], axis=-1)
        if record:
            x = task.sim.state
            states["position"][a, t] = x.position[a]
            states["reference"][a, t] = x.position[a] - res.e_p[a]
            states["euler"][a, t] = euler_zyx(x.rotation[a])
        ended = a & res.terminated
        steps_flown[ended], reason[ended] = t + 1, res.reason[ended]
        alive = a & ~res.terminated
        if on_step is not None:
            on_step(task, t)
        if not alive.any():
            break
    wall = time.perf_counter() - start
    return Episodes(seeds=seeds, time=cfg.sim.control_dt * np.arange(1, T + 1), **rec,
                    fallbacks_known=known, terminated=~alive, reason=reason, steps=steps_flown,
                    returns=returns,
                    position=states.get("position"), reference=states.get("reference"),
                    euler=states.get("euler"), wall_time=wall,
                    tube_radius=float(cfg.env.tube_radius))


@dataclass(frozen=True)
class Trace:
    """One episode of :class:`Episodes` (``time``, ``position``, ... without the K axis).

    Kept for the callers of :func:`fly`; new code uses :func:`run_episodes`.
    """

    time: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    euler: np.ndarray
    pos_error: np.ndarray
    att_error: np.ndarray
    fallbacks: np.ndarray
    wall_time: float

    def summary(self, settle: float = 0.0) -> dict[str, float]:
        """RMS and max errors over ``time >= settle`` and totals over the whole flight."""
        k = self.time >= settle
        return {
            "rms_position_error_m": float(np.sqrt(np.nanmean(self.pos_error[k] ** 2))),
            "max_position_error_m": float(np.nanmax(self.pos_error[k])),
            "max_attitude_error": float(np.nanmax(self.att_error[k])),
            "allocation_fallbacks": int(np.nansum(self.fallbacks)),
            "steps": int(np.sum(np.isfinite(self.pos_error))),
            "wall_time_s": float(self.wall_time),
        }


class _Callable:
    """Adapts a :data:`ThrustPolicy` function to the runner's convention."""

    def __init__(self, fn: ThrustPolicy):
        self.thrusts_and_fallback = fn


def trace(episodes: Episodes, k: int = 0) -> Trace:
    """Episode ``k`` of a recorded (``record=True``) run as a :class:`Trace`."""
    if episodes.position is None:
        raise ValueError("trace() needs run_episodes(..., record=True)")
    return Trace(episodes.time, episodes.position[k], episodes.reference[k], episodes.euler[k],
                 episodes.pos_error[k], episodes.att_error[k], episodes.fallbacks[k],
                 episodes.wall_time)


def fly(cfg: Config, policy: ThrustPolicy | object, seed: int = 0, steps: int | None = None,
        trajectory: Trajectory | None = None) -> Trace:
    """One recorded episode: ``trace(run_episodes(cfg, policy, [seed], ..., record=True))``.

    ``policy`` is a policy object (module convention) or a :data:`ThrustPolicy` function.
    """
    if not (hasattr(policy, "thrusts_and_fallback") or hasattr(policy, "act")):
        policy = _Callable(policy)
    return trace(run_episodes(cfg, policy, [seed], steps, trajectory, record=True))


def render_flight(cfg: Config, policy: object, seed: int = 0, every: int = 25,
                  steps: int | None = None, size: tuple[int, int] = (360, 360),
                  title: str | None = None) -> list[np.ndarray]:
    """Frames of one episode flown by :func:`run_episodes`, drawn by
    :class:`~cotransport_env.envs.render.TransportRenderer`.

    Args:
        cfg: scenario config; policy: any policy of the runner's convention.
        seed: episode seed; every: draw every ``every`` control steps (from step 0).
        steps: control steps (default ``cfg.sim.max_steps``); size: pixels (width, height).
        title: figure title (e.g. the policy name).

    Returns:
        RGB images (H, W, 3) uint8, one per drawn step, until the episode ends.
    """
    from cotransport_env.envs.render import TransportRenderer  # matplotlib only if asked

    frames: list[np.ndarray] = []
    trail: list[np.ndarray] = []
    state: dict = {}

    def draw(task: object, t: int) -> None:
        if not state:
            state["renderer"] = TransportRenderer(task.sim, size=size, title=title)
        trail.append(task.sim.state.position[0].copy())
        if t % every == 0:
            frames.append(state["renderer"].draw(np.asarray(trail)))

    try:
        run_episodes(cfg, policy, [seed], steps, on_step=draw)
    finally:
        if state:
            state["renderer"].close()
    return frames
