"""The run folder of a training run: checkpoints, the validation curve, interruption.

| file                 | written                              | role                         |
|----------------------|--------------------------------------|------------------------------|
| ``last.zip``         | at the start, every validation, end  | SB3 model to resume          |
| ``best.zip``         | when the validation error improved   | best model (evaluation)      |
| ``vecnormalize.npz`` | after ``last.zip``                   | reward normalisation (arrays)|
| ``state.json``       | after both: the commit point         | counters, ``wall_s``, best   |
| ``curve.csv``        | one row after each checkpoint        | validation curve             |

Every file is replaced atomically (``cotransport_env.files.atomic_write``).  A run killed at any
instant therefore resumes from the checkpoint that ``state.json`` describes, losing at most the
steps since; :func:`repair_curve` cuts ``curve.csv`` back to that checkpoint, and
:func:`remove_stale_temporaries` deletes what the kill left half-written.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from cotransport_env.files import atomic_write
from train.common import UsageError

RUN_FILES = ("args.json", "config.yaml", "state.json", "last.zip", "best.zip", "last.npz",
             "best.npz", "vecnormalize.npz", "curve.csv", "curve.png", "tb",
             "last.pt", "best.pt")  # the last two: train/ippo.py and train/mappo.py
CURVE_HEADER = "timesteps,wall_s,rms_pos_residual_m,rms_pos_controller_m"


class StopRequest:
    """The first SIGINT or SIGTERM received inside :func:`stop_on_signals`, or None.

    The signal only sets this; the training loop polls it between steps.  Raising from the
    handler instead would interrupt whatever runs, an optimiser step included: the model would
    be half-updated (Adam's state half-initialised) and its checkpoint impossible to resume.
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None

    @property
    def exit_status(self) -> int:
        """``128 + signal number``: 130 for SIGINT, 143 for SIGTERM (the shell's convention)."""
        return 128 + int(self.signum)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopRequest]:
    """Record SIGINT and SIGTERM in a :class:`StopRequest` (later ones are ignored) until the
    block ends; the previous handlers are restored after it.  Outside the main thread (where
    Python cannot install handlers) nothing is recorded: the caller's host stops the run."""
    request = StopRequest()

    def handler(signum: int, frame: object) -> None:
        if request.signum is None:
            request.signum = signum
            print(f"{signal.Signals(signum).name}: stopping at the next step, then saving",
                  file=sys.stderr)

    if threading.current_thread() is not threading.main_thread():
        yield request  # signals reach only the main thread (e.g. a Ray Tune trial's runner)
        return
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield request
    finally:
        for s, h in old.items():
            signal.signal(s, h)


LOCK_FILE = ".lock"  # held with flock(LOCK_EX) by the run using the folder; holds its pid
_HELD: dict[Path, int] = {}  # run folder (resolved) -> the lock's descriptor in this process


def lock_run_dir(run_dir: Path, flag: str = "--run-dir") -> None:
    """Take ``run_dir``'s exclusive lock (``run_dir/.lock``, ``fcntl.flock``) for this process
    until :func:`release_run_locks`, creating the folder; a folder another process holds is a
    :class:`UsageError` naming that process.  The kernel drops the lock when its process ends,
    however it ends, so a killed run never leaves the folder locked.  Taking a lock this
    process holds already is a no-op."""
    import fcntl

    key = run_dir.resolve()
    if key in _HELD:
        return
    if run_dir.exists() and not run_dir.is_dir():
        raise UsageError(f"{flag} {run_dir} is a file; allowed: a new or empty folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise UsageError(f"{flag} {run_dir} is in use by another run (pid {holder}); allowed: "
                         f"a folder no other run is using (wait for it, or stop it)") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _HELD[key] = fd


def release_run_locks() -> None:
    """Release every run-folder lock this process holds (the end of a run)."""
    while _HELD:
        os.close(_HELD.popitem()[1])  # closing the descriptor releases its flock


def releases_run_locks(main: Callable) -> Callable:
    """``main`` that releases the run-folder locks it took when it returns or raises."""
    import functools

    @functools.wraps(main)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        try:
            return main(*args, **kwargs)
        finally:
            release_run_locks()

    return wrapped


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete the temporary files that :func:`atomic_write` leaves behind when its process is
    killed (``.<name>.<random>.tmp``); returns them."""
    stale = [p for p in Path(folder).glob(".*.tmp") if p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def read_run_file(path: Path, read: Callable[[IO[bytes]], Any], what: str,
                  hint: str = "") -> Any:
    """``read(file)`` of a run-folder file, any failure a :class:`UsageError` naming it."""
    if not path.is_file():
        raise UsageError(f"{path} not found ({what}){hint}")
    try:
        with path.open("rb") as f:
            return read(f)
    except Exception as err:  # json, pickle and zip errors have no common base
        raise UsageError(f"{path} is unreadable ({what}: {type(err).__name__}: {err}){hint}"
                         ) from None


SCALARS = ("clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs", "norm_reward")


def normaliser_arrays(norm: object) -> dict[str, np.ndarray]:
    """The statistics of an SB3 ``VecNormalize`` as named arrays: the return statistics and
    the per-copy discounted returns, the observation statistics when it normalises those,
    and its settings."""
    out = {"ret_mean": norm.ret_rms.mean, "ret_var": norm.ret_rms.var,
           "ret_count": norm.ret_rms.count, "returns": norm.returns}
    if norm.norm_obs:
        out |= {"obs_mean": norm.obs_rms.mean, "obs_var": norm.obs_rms.var,
                "obs_count": norm.obs_rms.count}
    return {k: np.asarray(v) for k, v in out.items()} | \
        {k: np.asarray(getattr(norm, k)) for k in SCALARS}


def normaliser_bytes(norm: object) -> bytes:
    """:func:`normaliser_arrays` as an ``.npz`` of numbers (never a pickle: a pickle can run
    code when loaded)."""
    import io

    buf = io.BytesIO()
    np.savez(buf, **normaliser_arrays(norm))
    return buf.getvalue()


def restore_normaliser(path: Path, norm: object) -> None:
    """Set the statistics of the fresh ``VecNormalize`` ``norm`` from ``path``
    (:func:`normaliser_bytes`), each entry checked for name, shape, finiteness and sign against
    ``norm``'s own (a :class:`UsageError` naming the file and the entry otherwise)."""
    def read(f: IO[bytes]) -> dict:
        with np.load(f, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    stats = read_run_file(path, read, "reward normalisation statistics")
    want = normaliser_arrays(norm)
    if set(stats) != set(want):
        raise UsageError(f"{path}: entries {sorted(stats)}; allowed: exactly {sorted(want)}")
    for name, value in stats.items():
        shape = want[name].shape
        if value.shape != shape or value.dtype.kind not in "fiub" or not np.all(np.isfinite(value)):
            raise UsageError(f"{path}: {name} has shape {value.shape} ({value.dtype}); allowed: "
                             f"finite numbers of shape {shape}")
        if name.endswith(("_var", "_count")) and np.any(value < 0):
            raise UsageError(f"{path}: {name} is negative; allowed: >= 0")
    for name in SCALARS:
        if not np.isclose(float(stats[name]), float(want[name])):
            raise UsageError(f"{path}: {name} {stats[name].item()}; this run uses "
                             f"{want[name].item()}")
    rms_of = {"ret": norm.ret_rms} | ({"obs": norm.obs_rms} if norm.norm_obs else {})
    for prefix, rms in rms_of.items():
        rms.mean = stats[f"{prefix}_mean"].astype(float)
        rms.var = stats[f"{prefix}_var"].astype(float)
        rms.count = float(stats[f"{prefix}_count"])
    norm.returns = stats["returns"].astype(float)


def save_checkpoint(run_dir: Path, model: object, state: dict) -> None:
    """``last.zip`` (model), ``vecnormalize.npz`` and then ``state.json``, each atomically:
    ``state.json`` is the commit point, so everything it describes is on disk before it."""
    atomic_write(run_dir / "last.zip", model.save)
    data = normaliser_bytes(model.get_env())
    atomic_write(run_dir / "vecnormalize.npz", lambda f: f.write(data))
    state["num_timesteps"] = int(model.num_timesteps)
    atomic_write(run_dir / "state.json", lambda f: f.write(json.dumps(state, indent=1).encode()))


def append_row(curve: Path, row: str) -> None:
    """Append one line to ``curve.csv`` and flush it to disk."""
    with curve.open("a") as f:
        f.write(row + "\n")
        f.flush()
        os.fsync(f.fileno())


def repair_curve(curve: Path, upto: int, last_row: str | None) -> None:
    """Make ``curve.csv`` agree with the checkpoint being resumed: rows of later timesteps (a
    timeline the resume discards), repeated timesteps and partial lines removed; the
    checkpoint's own validation row (``last_row``, kept in ``state.json``) restored."""
    lines = curve.read_text().splitlines()[1:] if curve.exists() else []
    rows: dict[int, str] = {}
    for line in lines:
        values = line.split(",")
        try:
            step, _ = int(values[0]), [float(x) for x in values[1:]]
        except ValueError:
            continue
        if len(values) == 4 and step <= upto:
            rows.setdefault(step, line)
    if last_row:
        rows[int(last_row.split(",")[0])] = last_row
    text = "\n".join([CURVE_HEADER] + [rows[k] for k in sorted(rows)]) + "\n"
    if not curve.exists() or curve.read_text() != text:
        atomic_write(curve, lambda f: f.write(text.encode()))


def clear_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Refuse a non-empty ``run_dir`` (its lock file aside), or with ``overwrite`` delete the
    run files in it; call it with the folder's lock held (:func:`lock_run_dir`)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise UsageError(f"--run-dir {run_dir} is a file; allowed: a new or empty folder")
    if not run_dir.exists() or all(p.name == LOCK_FILE for p in run_dir.iterdir()):
        return
    present = [name for name in RUN_FILES if (run_dir / name).exists()]
    if not overwrite:
        held = ", ".join(present) or "no run files"
        raise UsageError(
            f"--run-dir {run_dir} already exists and is not empty ({held}); allowed: a new or "
            f"empty folder, --resume {run_dir} to continue its run, or --overwrite to replace "
            f"its run files")
    for name in present:
        path = run_dir / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    remove_stale_temporaries(run_dir)


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
