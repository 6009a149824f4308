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


def dataclass_parser(cls: type, description: str, types: dict[str, type] | None = None,
                     list_help: str | None = None) -> argparse.ArgumentParser:
    """An argument parser with one ``--flag`` per field of the dataclass ``cls`` (CleanRL
    style): booleans as ``--x/--no-x``, lists as ``--x a b`` (the flag may also repeat), other
    fields typed by their default or by ``types`` (for fields whose default is None).  Each
    flag's help is the field's trailing ``# comment`` or its docstring (a string right after
    the field), followed by its default."""
    import ast
    import inspect
    import io
    import textwrap
    import tokenize

    source = textwrap.dedent(inspect.getsource(cls))
    comments = {tok.start[0]: tok.string.lstrip("# ").strip()
                for tok in tokenize.generate_tokens(io.StringIO(source).readline)
                if tok.type == tokenize.COMMENT}
    helps: dict[str, str] = {}
    body = ast.parse(source).body[0].body
    for node, after in zip(body, body[1:] + [None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            text = comments.get(node.end_lineno, "")
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) \
                    and isinstance(after.value.value, str):
                text = " ".join(after.value.value.split())
            helps[node.target.id] = text
    p = argparse.ArgumentParser(description=description)
    for name, default in asdict(cls()).items():
        flag = "--" + name.replace("_", "-")
        text = helps.get(name, "")
        if isinstance(default, list):
            text = f"{text} ({list_help or 'one or more; the flag may also repeat'})".strip()
        if "default" not in text:  # comments such as "(default runs/...)" say it better
            text = f"{text} (default: %(default)s)".strip()
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=default,
                           help=text)
        elif isinstance(default, list):
            p.add_argument(flag, nargs="+", action="extend", default=[], help=text)
        else:
            p.add_argument(flag, type=(types or {}).get(name, type(default)), default=default,
                           help=text)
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
