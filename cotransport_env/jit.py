"""Numba compilation of the numerical core: one decorator, and an on-disk cache that cannot go
stale.

Every equation of the package is written once, as a function of one row (one robot, one
assembly) decorated with :func:`kernel`; the batched public functions are loops over those rows,
and the fused per-step path composes the same functions.  ``NUMBA_DISABLE_JIT=1`` runs all of it
as plain Python (for debugging, and a CI subset).

Cache.  Numba checks a cached kernel against its own source file only, so after an edit to a
kernel that a kernel in another file calls, the caller's cache would be stale.  Here the kernels
of each module are cached in a folder named by a digest of that module's source and of every
package module it imports, transitively (:func:`module_digests`; a kernel can call only what
its module imports): an edit selects new, empty folders for exactly the modules whose compiled
code may depend on it, and nothing is ever reused across different sources, while an edit of a
module no kernel module imports (``metrics.py``, say) recompiles nothing.  The folders are
``$NUMBA_CACHE_DIR/cotransport_env-numba/<digest>`` when that variable is set, else
``$XDG_CACHE_HOME/cotransport_env/numba/<digest>`` (``~/.cache/...``).  That folder must be
private: owned by the user and writable by nobody else (Numba unpickles the index files it
finds, so a planted one runs code).  When it is not private or not writable, or there is no
home folder, the kernels go to ``$TMPDIR/cotransport_env-numba-<uid>`` if that is private too,
else to a new ``mkdtemp`` folder (with a warning).

Pruning.  ``NUMBA_CACHE_DIR`` is shared with Numba and every other project that uses it (and is
sometimes ``.`` or the system temp folder), so the package deletes only what it made itself: in
its own folder (the parent of the digest folders, tagged with a ``CACHEDIR.TAG`` that says so),
a folder named by a digest, unused for a week, holding nothing but Numba's cache files
(``*.nbi``, ``*.nbc``, in Numba's per-source subfolders).  Anything else, there or beside it,
is never touched.

Plain forms.  A wrapper called on a handful of rows (the reference's yaw integration, one
environment's initial attitude) runs its kernel's Python code (:func:`plain`,
:func:`rows_kernel`): on a first run that saves the compile, and warm it is as fast.

Error model.  ``error_model="numpy"``: a division by zero gives inf or NaN as in NumPy instead
of raising ``ZeroDivisionError`` in the middle of a step; the environments then terminate the
episode with reason ``"nonfinite"``.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import stat
import tempfile
import time
import types
import warnings
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

# Threads: Numba's default threading layer (OpenMP here) with its default wait policy.  The
# package sets nothing in the process environment.  It once set ``OMP_WAIT_POLICY=PASSIVE``,
# because spinning OpenMP threads slowed a parallel step at B = 1024 from 0.43 to 8.0 ms when
# the other core was busy.  That setting also reached PyTorch's OpenMP threads in the same
# process: SB3 PPO at 128 x 8 learned at 65,000 instead of 150,000 transitions/s, and at 8 x 8
# 2.7x slower.  On a machine whose cores are busy with other jobs, set OMP_WAIT_POLICY=PASSIVE
# or NUMBA_NUM_THREADS=1 yourself (README, Benchmarks).

PACKAGE_DIR = Path(__file__).resolve().parent
STALE_AFTER_S = 7 * 24 * 3600.0


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


IMPORT = re.compile(rb"^[ \t]*from[ \t]+(\.*)([\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#]*)"
                    rb"|^[ \t]*import[ \t]+([^\n#]+)", re.M)


def imports(source: bytes, package: str, modules: set[str]) -> set[str]:
    """The package modules that ``source`` (a module of ``package``) imports anywhere, in
    functions too: ``import a.b``, ``from a.b import c`` (and ``a.b.c`` when that is a module),
    relative imports resolved against ``package``.  A text scan, not a parse (``ast`` took
    2 s of every import on a loaded machine): it may also see an import in a docstring,
    which only adds a dependency, never loses one (``tests/test_jit.py`` checks it against
    ``ast``)."""
    out = set()
    for dots, module, names, plain in IMPORT.findall(source):
        if plain:
            out |= {n.split()[0] for n in plain.decode().split(",") if n.strip()}
            continue
        parts = package.split(".")
        up = parts[:len(parts) - len(dots) + 1] if dots else []  # "." is package itself
        base = ".".join(up + ([module.decode()] if module else []))
        words = names.decode().strip("()").replace("\n", " ").split(",")
        out |= {base} | {f"{base}.{w.split()[0]}" for w in words if w.strip()}
    return out & modules


def module_digests(root: Path = PACKAGE_DIR) -> dict[str, str]:
    """Hex digest (16 characters) of each module of the package under ``root``, over its own
    source and the sources of every package module it imports, transitively (and Numba's
    version).  A kernel can call only what its module imports, so an edit changes the digest
    of exactly the modules whose compiled code may depend on it."""
    paths = {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    own, deps = {}, {}
    for name, path in paths.items():
        source = path.read_bytes()
        own[name] = hashlib.sha256(str(path.relative_to(root)).encode() + b"\0" + source
                                   ).hexdigest()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps[name] = imports(source, package, set(paths))
    out = {}
    for name in paths:
        seen, todo = {name}, [name]
        while todo:
            for dep in deps[todo.pop()] - seen:
                seen.add(dep)
                todo.append(dep)
        h = hashlib.sha256(numba.__version__.encode())
        for dep in sorted(seen):
            h.update(own[dep].encode())
        out[name] = h.hexdigest()[:16]
    return out


def _unusable(folder: Path) -> str | None:
    """Why ``folder`` cannot hold the kernel cache, or None when it can: it is created (mode
    0700) or exists, is a folder owned by this user that no other user can write to, and takes
    a file.

    Why the owner and mode (the check ``ssh`` makes of ``~/.ssh``): Numba unpickles the index
    files (``*.nbi``) it finds in a cache folder, so whoever can write one there runs code in
    this process at the first step.
    """
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        try:
            folder.mkdir(mode=0o700)
        except FileExistsError:
            pass
        info = folder.stat()
    except OSError:
        return "is not writable"
    if not stat.S_ISDIR(info.st_mode):
        return "is not a folder"
    if os.name == "posix":
        if info.st_uid != os.getuid():
            return f"is owned by another user (uid {info.st_uid})"
        if info.st_mode & 0o022:
            return (f"is writable by other users (mode {stat.S_IMODE(info.st_mode):04o}; "
                    f"chmod go-w it to use it)")
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return "is not writable"
    return None


def _home_cache() -> Path | None:
    """``$XDG_CACHE_HOME``, else ``~/.cache``; None when neither names an absolute folder (a
    relative XDG path is to be ignored, says the XDG specification; ``HOME=''`` would give
    ``/.cache``)."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):
        return Path(xdg)
    home = os.environ["HOME"] if "HOME" in os.environ else str(Path.home())
    return Path(home) / ".cache" if os.path.isabs(home) else None


CACHE_TAG = "CACHEDIR.TAG"
CACHE_TAG_TEXT = ("Signature: 8a477f597d28d172789f06886806bc55\n"
                  "# cotransport_env's Numba cache (cotransport_env/jit.py): digest-named folders\n"
                  "# of compiled kernels, each removed after a week unused.\n")
DIGEST_NAME = re.compile(r"[0-9a-f]{16}")
CACHE_FILE_SUFFIXES = (".nbi", ".nbc")


def _tag(base: Path) -> bool:
    """Whether ``base`` is the package's own cache parent: tagged with :data:`CACHE_TAG`, which
    is written when ``base`` holds nothing but digest folders (a folder the package made, or an
    older cache of the same layout)."""
    tag = base / CACHE_TAG
    if tag.is_file():
        return tag.read_text().startswith(CACHE_TAG_TEXT.split("\n")[0])
    if any(p.name != CACHE_TAG and not (DIGEST_NAME.fullmatch(p.name) and p.is_dir())
           for p in base.iterdir()):
        return False  # somebody else's folder: never tag, never prune
    tag.write_text(CACHE_TAG_TEXT)
    return True


def _is_ours(folder: Path) -> bool:
    """A digest-named real folder holding only Numba cache files (``*.nbi``, ``*.nbc``, in
    Numba's per-source subfolders), and no links."""
    if folder.is_symlink() or not folder.is_dir() or not DIGEST_NAME.fullmatch(folder.name):
        return False
    for root, dirs, files in os.walk(folder):
        paths = [Path(root, d) for d in dirs] + [Path(root, f) for f in files]
        if any(p.is_symlink() for p in paths) or \
                any(not f.endswith(CACHE_FILE_SUFFIXES) for f in files):
            return False
    return True


def _prune(parent: Path, keep: set[str]) -> None:
    """Remove the digest folders in ``parent`` not in ``keep`` that the package made and did
    not use for ``STALE_AFTER_S`` (see the module docstring); nothing when ``parent`` is not
    the package's own folder."""
    now = time.time()
    try:
        if not _tag(parent):
            return
        for other in parent.iterdir():
            if other.name not in keep and _is_ours(other) \
                    and now - other.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(other, ignore_errors=True)
    except OSError:
        pass


def cache_root() -> Path:
    """The folder of the per-module cache folders (see the module docstring), created, and
    private to this user (:func:`_unusable`)."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    home = _home_cache()
    if user:
        base = Path(user) / "cotransport_env-numba"  # not importable: never shadows the package
    elif home is not None:
        base = home / "cotransport_env" / "numba"
    else:
        base = None
    why = _unusable(base) if base is not None else None
    if base is not None and why is None:
        return base
    fallback = Path(tempfile.gettempdir()) / f"cotransport_env-numba-{os.getuid()}"
    if _unusable(fallback) is not None:  # planted by somebody else, say: a fresh one
        fallback = Path(tempfile.mkdtemp(prefix="cotransport_env-numba-"))
    cause = (f"the Numba cache folder {base} {why}" if base is not None else
             f"no cache folder: HOME ({os.environ.get('HOME')!r}) is not an absolute path")
    warnings.warn(f"cotransport_env: {cause}; compiled kernels are cached in {fallback} "
                  f"instead (set NUMBA_CACHE_DIR to choose)", RuntimeWarning, stacklevel=2)
    return fallback


CACHE_ROOT = cache_root()
DIGESTS = module_digests()
_prune(CACHE_ROOT, set(DIGESTS.values()))


@functools.cache
def cache_folder(module: str) -> Path:
    """The cache folder of the kernels of ``module`` (``CACHE_ROOT/<its digest>``), created
    and marked as used (its modification time: what pruning reads)."""
    folder = CACHE_ROOT / DIGESTS[module]
    folder.mkdir(parents=True, exist_ok=True)
    os.utime(folder)
    return folder


def _compile(fn: Callable, parallel: bool, inline: bool) -> Callable:
    # Numba resolves a function's cache folder when caching is enabled, at decoration; the
    # folder is set only for that moment so that other users of Numba keep their own.
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_folder(fn.__module__))
    try:
        return numba.njit(cache=True, error_model="numpy", parallel=parallel,
                          inline="always" if inline else "never")(fn)
    finally:
        numba.config.CACHE_DIR = saved


def kernel(fn: Callable | None = None, *, parallel: bool = False, inline: bool = False
           ) -> Callable:
    """``numba.njit`` with the package's options: cached (see above), NumPy error model,
    ``parallel`` for the loops over environments that use ``numba.prange``, and ``inline`` for
    the row functions that hot loops call.

    Why inline: every array passed to, or viewed in, a compiled call that is not inlined costs
    an atomic reference-count increment and decrement; for the per-robot row functions that
    made the loops several times slower (``benchmarks/bench_trees.py``; the figures:
    ``benchmarks/results/design_measurements.md``).  Inlined at Numba's level, the pairs are
    pruned and the views are free.
    """
    if fn is None:
        return lambda f: _compile(f, parallel, inline)
    return _compile(fn, parallel, inline)


def serial_and_parallel(fn: Callable) -> tuple[Callable, Callable]:
    """``fn`` (a loop over environments or rows with ``numba.prange``) compiled twice: serial,
    and on all Numba threads.

    The parallel one is compiled from a renamed copy of ``fn``: Numba's on-disk cache is keyed
    by the function's name and signature, not by ``parallel``, so two variants of one function
    would load each other's code.
    """
    twin = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_parallel",
                              fn.__defaults__, fn.__closure__)
    twin.__qualname__ = fn.__qualname__ + "_parallel"
    twin.__doc__ = fn.__doc__
    return kernel(fn), kernel(twin, parallel=True)


PLAIN_ROWS = 16
"""Batches of at most this many rows may run a kernel as plain Python (:func:`plain`): on a
first run, compiling a small row kernel costs far more CPU than a few rows in Python
(``benchmarks/bench_cold_start.py``; the figures: ``benchmarks/results/design_measurements.md``)."""


@functools.cache
def plain(dispatcher: Callable) -> Callable:
    """The plain-Python form of a kernel: its Python function, with every kernel it calls
    (the globals of its module that are kernels) replaced by their plain forms, recursively;
    the same code as under ``NUMBA_DISABLE_JIT=1``, for this one call tree.

    Why: a call that runs a few rows once (the reference's yaw integration, one environment's
    initial attitude) is cheaper in Python than its compile on a first run, and no slower warm
    (``benchmarks/bench_cold_start.py``).  Anything that is not a Numba dispatcher is returned
    as it is.
    """
    if not isinstance(dispatcher, numba.core.registry.CPUDispatcher):
        return dispatcher
    fn = dispatcher.py_func
    scope = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        value = scope.get(name)
        if isinstance(value, numba.core.registry.CPUDispatcher):
            scope[name] = plain(value)
    twin = types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__,
                              fn.__closure__)
    twin.__qualname__, twin.__doc__ = fn.__qualname__, fn.__doc__
    return twin


def broadcast_rows(a: object, batch: tuple, tail: tuple = ()) -> np.ndarray:
    """``a`` broadcast to ``batch + tail``, as a new C-contiguous float64 array (M,) + tail
    with ``M = prod(batch)``: the rows a batched wrapper hands to its row kernel.  Always a new
    array, so a kernel may write into it without touching the caller's."""
    out = np.empty(tuple(batch) + tuple(tail))
    out[...] = a
    return out.reshape((-1,) + tuple(tail))


def rows_kernel(dispatcher: Callable, rows: int) -> Callable:
    """``dispatcher`` itself, or its :func:`plain` form for at most :data:`PLAIN_ROWS` rows."""
    return plain(dispatcher) if rows <= PLAIN_ROWS else dispatcher


def is_cached(dispatcher: Callable) -> bool:
    """Whether ``dispatcher`` is compiled in this process or has an index in the cache folder
    (True under ``NUMBA_DISABLE_JIT=1``: nothing to compile)."""
    if not isinstance(dispatcher, numba.core.registry.CPUDispatcher):
        return True
    if dispatcher.signatures:
        return True
    name = dispatcher.py_func.__qualname__
    return any(Path(dispatcher.stats.cache_path).glob(f"*.{name}-*.nbi"))


def entry_point(dispatcher: Callable, *args: object) -> Callable:
    """The compiled entry point of ``dispatcher`` for the types of ``args``.

    Why: Numba types every argument on every call, and for the record arguments of the fused
    step (named tuples of arrays) that costs more than the call itself at B = 1 (the figures:
    ``benchmarks/results/design_measurements.md``).  The entry point skips the typing: callers
    must pass arguments of exactly these types (the same buffers, or new ones made the same way).
    Under ``NUMBA_DISABLE_JIT=1`` this is the plain Python function.
    """
    if not isinstance(dispatcher, numba.core.registry.CPUDispatcher):
        return dispatcher
    sig = tuple(numba.typeof(a) for a in args)
    dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point
