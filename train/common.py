"""Shared pieces of training and evaluation: atomic files, the feature VecEnv, batched episodes.

Seed ranges (disjoint, so evaluation never sees a training episode):

| use                        | seeds                                      |
|----------------------------|--------------------------------------------|
| evaluation (``evaluate``)  | ``S, S+1, ...`` with S = 0 by default      |
| validation during training | ``VALIDATION_SEED + k`` (900 000 + k)      |
| training copies            | ``TRAIN_SEED_BASE + 100 000 seed + m N``   |
| ... after the r-th resume  | the same plus ``1000 r``                   |

Every copy's episodes after the first continue its generator, so all training draws come from
generators seeded at or above ``TRAIN_SEED_BASE`` (the ranges of different run seeds and resumes
stay apart while ``M N < 1000`` and there are fewer than 100 resumes).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from cotransport_env.config import Config, with_overrides
from cotransport_env.control.policy import thrust_to_action
from cotransport_env.envs.task import TransportTask
from cotransport_env.sim.simulator import hover_thrust

VALIDATION_SEED = 900_000
TRAIN_SEED_BASE = 1_000_000


class _OneLineErrors(argparse.ArgumentParser):
    """argparse, but a bad option is one line (``prog: error: ...``, exit 2), no usage dump."""

    def error(self, message: str) -> None:  # noqa: D102 (argparse's hook)
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def dataclass_parser(cls: type, description: str, types: dict[str, type] | None = None,
                     list_help: str | None = None) -> argparse.ArgumentParser:
    """An argument parser with one ``--flag`` per field of the dataclass ``cls`` (CleanRL
    style): booleans as ``--x/--no-x``, lists repeatable, other fields typed by their default
    or by ``types`` (for fields whose default is None)."""
    p = _OneLineErrors(description=description)
    for name, default in asdict(cls()).items():
        flag = "--" + name.replace("_", "-")
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        elif isinstance(default, list):
            p.add_argument(flag, action="append", default=[], help=list_help)
        else:
            p.add_argument(flag, type=(types or {}).get(name, type(default)), default=default)
    return p


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Write a file through ``write(fileobj)`` atomically: a temporary file in the same folder,
    flushed and fsync'ed, then ``os.replace``d over ``path``.  If ``write`` raises, ``path`` is
    untouched and the temporary file removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600 files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class UsageError(ValueError):
    """Bad command-line input or run folder; :func:`cli` prints it as one line and exits 2."""


def explicit_flags(cls: type, argv: list[str] | None, **parser_kwargs: Any) -> set[str]:
    """The fields of ``cls`` whose options ``argv`` actually gives (``{"num_envs"}``), for
    the parser ``dataclass_parser(cls, **parser_kwargs)``."""
    unset = object()
    parser = dataclass_parser(cls, **parser_kwargs)
    parser.set_defaults(**{name: unset for name, v in asdict(cls()).items()
                           if not isinstance(v, list)})
    return {k for k, v in vars(parser.parse_args(argv)).items() if v is not unset and v != []}


def cli(main: Callable[[], Any], prog: str) -> None:
    """Run ``main()``; a :class:`UsageError` or ``ValueError`` from config validation becomes
    ``<prog>: error: <message>`` on stderr and exit status 2 (argparse's convention)."""
    from cotransport_env.config import ConfigError

    try:
        main()
    except (UsageError, ConfigError) as err:
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        raise SystemExit(2) from None


def train_seed(seed: int) -> int:
    """The VecEnv seed of training run ``seed`` (see the module table)."""
    return TRAIN_SEED_BASE + 100_000 * int(seed)


@dataclass
class EpisodeStats:
    """Per-episode metrics of :func:`run_episodes`, each (K,) unless noted.

    Attributes:
        rms_pos, max_pos: m, RMS and max true ``|e_p|`` over the flown steps.
        rms_att: RMS ``|e_R|`` (eq. 9).
        success: 1.0 if the episode reached ``max_steps`` without termination.
        effort: N, RMS over steps and rotors of the thrust command minus hover ``m g / 4N``.
        fallbacks: allocation fallbacks (robot-steps) over the episode.
        pos_error, att_error: (K, T) per-step ``|e_p|`` (m) and ``|e_R|``, NaN after a termination.
        time: (T,) s.
    """

    rms_pos: np.ndarray
    max_pos: np.ndarray
    rms_att: np.ndarray
    success: np.ndarray
    effort: np.ndarray
    fallbacks: np.ndarray
    pos_error: np.ndarray
    att_error: np.ndarray
    time: np.ndarray

    METRICS = ("rms_pos", "max_pos", "rms_att", "success", "effort", "fallbacks")


def run_episodes(cfg: Config, policy: Any, seeds: list[int], steps: int | None = None,
                 ) -> EpisodeStats:
    """Fly one episode per seed, all in one batch, with a thrust policy.

    Args:
        cfg: scenario; episode ``k`` draws from ``numpy.random.default_rng(seeds[k])``.
        policy: has ``thrusts_and_fallback(obs (K, N, OBS_DIM)) -> (thrusts N, flags)`` and
            optionally ``reset()`` (called once before the first step).
        seeds: episode seeds.
        steps: control steps (default ``cfg.sim.max_steps``).
    """
    cfg = with_overrides(cfg, action_mode="thrust")
    K, T = len(seeds), cfg.sim.max_steps if steps is None else steps
    task = TransportTask(cfg, K)
    obs = task.reset([np.random.default_rng(s) for s in seeds])
    if hasattr(policy, "reset"):
        policy.reset()
    f_max = cfg.quadrotor.f_max
    hover = hover_thrust(cfg)
    alive = np.ones(K, bool)
    ep, eR = np.full((K, T), np.nan), np.full((K, T), np.nan)
    eff, fb, n = np.zeros(K), np.zeros(K), np.zeros(K)
    for t in range(T):
        thrusts, fallback = policy.thrusts_and_fallback(obs)
        res = task.step(thrust_to_action(thrusts, f_max))
        obs = res.obs
        ep[alive, t] = np.linalg.norm(res.e_p[alive], axis=-1)
        eR[alive, t] = np.linalg.norm(res.e_R[alive], axis=-1)
        eff[alive] += np.mean((res.thrust[alive] - hover) ** 2, axis=(1, 2))
        fb[alive] += np.sum(fallback[alive], axis=-1)
        n[alive] += 1
        alive &= ~res.terminated
        if not alive.any():
            break
    return EpisodeStats(
        rms_pos=np.sqrt(np.nanmean(ep ** 2, 1)), max_pos=np.nanmax(ep, 1),
        rms_att=np.sqrt(np.nanmean(eR ** 2, 1)), success=alive.astype(float),
        effort=np.sqrt(eff / np.maximum(n, 1)), fallbacks=fb, pos_error=ep, att_error=eR,
        time=cfg.sim.control_dt * np.arange(1, T + 1))
