"""The run folder of a training run: checkpoints, the validation curve, interruption.

| file                 | written                              | role                         |
|----------------------|--------------------------------------|------------------------------|
| ``last.zip``         | at the start, every validation, end  | SB3 model to resume          |
| ``best.zip``         | when the validation error improved   | best model (evaluation)      |
| ``vecnormalize.npz`` | after ``last.zip``                   | reward normalisation (arrays)|
| ``state.json``       | after both: the commit point         | counters, ``wall_s``, best   |
| ``curve.csv``        | one row after each checkpoint        | validation curve             |
| ``.cotransport_env-run`` | when the run folder is made      | marker: a run folder of ours |

Every file is replaced atomically (``cotransport_env.files.atomic_write``).  A run killed at any
instant therefore resumes from the checkpoint that ``state.json`` describes, losing at most the
steps since; :func:`repair_curve` cuts ``curve.csv`` back to that checkpoint, and
:func:`remove_stale_temporaries` deletes what the kill left half-written.

``--overwrite`` deletes only what a run of ours wrote (:func:`overwritten`), and only in a
folder that carries the marker :data:`RUN_MARKER`; it never follows a link.
"""

from __future__ import annotations

import contextlib
import json
import os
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
             "best.npz", "vecnormalize.npz", "curve.csv", "curve.png", "base.json",
             "mixture.yaml", "tb", "last.pt", "best.pt")  # .pt: train/ippo.py, train/mappo.py
RUN_MARKER = ".cotransport_env-run"
RUN_MARKER_TEXT = ("A run folder made by cotransport_env's train/ scripts: --overwrite deletes "
                   "the run files in it\n(train/runs/folder.py: RUN_FILES) and nothing else.\n")
TB_EVENTS = "events.out.tfevents."  # TensorBoard's event files: ours in tb/ and tb/<SB3 run>/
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
_MADE: set[Path] = set()  # the run folders (resolved) whose lock file this process created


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
    if run_dir.is_symlink():
        raise UsageError(f"{flag} {run_dir} is a symbolic link to {key}; allowed: a real "
                         f"folder (give {key} itself to use that one)")
    if run_dir.exists() and not run_dir.is_dir():
        raise UsageError(f"{flag} {run_dir} is a file; allowed: a new or empty folder")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            _MADE.add(key)
        except FileExistsError:
            fd = os.open(run_dir / LOCK_FILE, os.O_RDWR)
    except OSError as err:
        raise UsageError(f"{flag} {run_dir} cannot be written ({err.strerror}); allowed: a "
                         f"folder this user can write to") from None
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
    _MADE.clear()


def _leave(run_dir: Path) -> None:
    """Release ``run_dir``'s lock and delete its lock file if this process made it: a folder
    that is not ours is left as it was found."""
    key = run_dir.resolve()
    if key in _HELD:
        os.close(_HELD.pop(key))
    if key in _MADE:
        _MADE.discard(key)
        (run_dir / LOCK_FILE).unlink(missing_ok=True)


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


def _temporaries(folder: Path) -> list[Path]:
    """What :func:`atomic_write` leaves of the run files when its process is killed
    (``.<name>.<random>.tmp``)."""
    return sorted(p for name in RUN_FILES for p in folder.glob(f".{name}.*.tmp")
                  if p.is_file() and not p.is_symlink())


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete the temporaries of the run files in ``folder`` (:func:`_temporaries`), and no
    other file; returns them."""
    stale = _temporaries(Path(folder))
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


def overwritten(run_dir: Path) -> list[Path]:
    """What ``--overwrite`` deletes in ``run_dir`` (a folder carrying :data:`RUN_MARKER`), in
    order: the files named in :data:`RUN_FILES` (a link: the link itself, never its target),
    TensorBoard's event files in ``tb/`` and its subfolders, the temporaries of those names,
    then the folders of ``tb/`` that this empties.  Anything else stays."""
    files = []
    for name in RUN_FILES:
        path = run_dir / name
        if path.is_symlink() or (path.is_file() and name != "tb"):
            files.append(path)
        elif name == "tb" and path.is_dir():
            files += sorted(p for p in [*path.glob(TB_EVENTS + "*"), *path.glob(f"*/{TB_EVENTS}*")]
                            if p.is_file() and not p.is_symlink() and not p.parent.is_symlink())
    files += _temporaries(run_dir)
    tb = run_dir / "tb"
    if not tb.is_dir() or tb.is_symlink():
        return files
    gone = set(files)
    folders = [d for d in sorted(tb.iterdir()) if d.is_dir() and not d.is_symlink()
               and all(p in gone for p in d.iterdir())]
    if all(p in gone or p in folders for p in tb.iterdir()):
        folders.append(tb)
    return files + folders


def _tree(folder: Path) -> list[Path]:
    """Every file, link and empty folder under ``folder`` but our lock and marker, links not
    followed."""
    out = []
    for root, dirs, files in os.walk(folder):
        out += [Path(root, n) for n in files] + [Path(root, n) for n in dirs if
                                                 Path(root, n).is_symlink() or
                                                 not any(Path(root, n).iterdir())]
    return sorted(p for p in out if p.parent != folder or p.name not in (LOCK_FILE, RUN_MARKER))


def _names(run_dir: Path, paths: list[Path], most: int | None = None) -> str:
    names = [str(p.relative_to(run_dir)) + ("/" if p.is_dir() and not p.is_symlink() else "")
             for p in paths]
    if most is not None and len(names) > most:
        names = names[:most] + [f"and {len(names) - most} more"]
    return ", ".join(names) or "nothing"


def clear_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Make ``run_dir`` a new run's folder, marked with :data:`RUN_MARKER`: it must be empty
    (its lock file aside), or with ``overwrite`` a marked folder, whose run files are deleted
    (:func:`overwritten`, and nothing else).  A refusal lists exactly what ``--overwrite``
    would delete.  Call it with the folder's lock held (:func:`lock_run_dir`)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise UsageError(f"--run-dir {run_dir} is a file; allowed: a new or empty folder")
    held = sorted(p for p in run_dir.iterdir() if p.name not in (LOCK_FILE, RUN_MARKER)) \
        if run_dir.exists() else []
    if held and not (run_dir / RUN_MARKER).is_file():
        _leave(run_dir)
        raise UsageError(
            f"--run-dir {run_dir} already exists and is not empty ({_names(run_dir, held, 10)}), "
            f"and no run of ours made it (it has no {RUN_MARKER} marker), so --overwrite "
            f"deletes nothing in it; allowed: a new or empty folder, or --resume {run_dir} if "
            f"it is a run folder of ours")
    doomed = overwritten(run_dir) if held else []
    if held and not overwrite:
        kept = [p for p in _tree(run_dir) if p not in doomed
                and not any(d in p.parents for d in doomed)]
        raise UsageError(
            f"--run-dir {run_dir} already exists and is not empty; allowed: a new or empty "
            f"folder, --resume {run_dir} to continue its run, or --overwrite to replace its "
            f"run files. --overwrite would delete: {_names(run_dir, doomed)}"
            + (f"; and keep: {_names(run_dir, kept, 10)}" if kept else ""))
    for path in doomed:
        path.rmdir() if path.is_dir() and not path.is_symlink() else path.unlink()
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / RUN_MARKER, lambda f: f.write(RUN_MARKER_TEXT.encode()))


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
