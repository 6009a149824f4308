"""Mutation testing by hand: apply each mutant of a list to a copy of the tree, run the tests
it names, and report which mutants the tests kill.

Run from the repository root (not collected by pytest, not run in CI: a pass takes minutes to
an hour)::

    python tests/mutation/run.py                       # every mutant of tests/mutation/mutants.toml
    python tests/mutation/run.py --only conn-entry-dist metrics-unflown
    python tests/mutation/run.py --check               # only that every mutant still applies
    python tests/mutation/run.py --out tests/mutation/results.json

The mutant list (TOML, ``[[mutant]]`` tables) gives for each: ``id``, ``file`` (relative to
the root), ``find`` (a snippet that must occur exactly once in the file), ``replace``,
``tests`` (pytest arguments: files or node ids, the targeted tests only) and ``why`` (what the
mutant breaks).  A mutant is *killed* when its tests fail (pytest exit status 1), stop on a
collection or import error (2), or time out; it *survives* when they pass (0).  Any other status
(no tests collected, a usage error) and a ``find`` that no longer occurs exactly once make the
mutant *invalid*: fix the list.  A mutant that survives and whose entry states why no test can
tell it from the original (``equivalent = "..."``, e.g. a change that only matters for inputs
that rounding never produces) counts as *equivalent*.  The score is killed / (killed +
survived).

Safety: the working tree is never written.  Its files (``git ls-files``: tracked and untracked
but not ignored, as they are on disk) are copied into ``--workdir`` (default
``$TMPDIR/cotransport-mutation``), every mutant is written into that copy and restored from
the original text in a ``finally`` (also on Ctrl-C), and the tests run there with
``PYTHONPATH`` set to the copy.  The copy keeps its path between runs: the package's Numba
cache folders are named by the digest of each module's source (``jit.py``) and Numba's own
entries by the source file's absolute path, so a new ``--workdir`` compiles every kernel once
(minutes), and after that only the modules that a mutant changes (and the modules importing
them) compile again.

Before the mutants, the union of their tests runs on the unmutated copy; a failure there stops
the run (a mutant cannot be judged against tests that already fail).  Tests run under
``nice -n 10`` with pytest's cache plugin off and ``-x`` (the first failure decides).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LIST = Path(__file__).with_name("mutants.toml")
KILLED, SURVIVED, INVALID, EQUIVALENT = "killed", "survived", "invalid", "equivalent"


@dataclass(frozen=True)
class Mutant:
    """One source edit and the tests that must notice it."""

    id: str
    file: str
    find: str
    replace: str
    tests: tuple[str, ...]
    why: str = ""
    equivalent: str = ""


@dataclass
class Outcome:
    """What happened to one mutant: ``status`` (killed, survived, invalid), ``detail`` (pytest's
    exit status, ``timeout`` or why it is invalid), ``seconds`` of wall time."""

    id: str
    file: str
    status: str
    detail: str
    seconds: float
    why: str


def load(path: Path) -> list[Mutant]:
    """The mutants of a TOML list; a clear error naming the entry for a missing field or a
    repeated id."""
    with open(path, "rb") as f:
        rows = tomllib.load(f).get("mutant", [])
    out, seen = [], set()
    for k, row in enumerate(rows):
        missing = [f for f in ("id", "file", "find", "replace", "tests") if f not in row]
        if missing:
            raise SystemExit(f"{path}: mutant {k} ({row.get('id', '?')}) lacks {missing}")
        if row["id"] in seen:
            raise SystemExit(f"{path}: mutant id {row['id']!r} appears twice")
        seen.add(row["id"])
        out.append(Mutant(row["id"], row["file"], row["find"], row["replace"],
                          tuple(row["tests"]), row.get("why", ""), row.get("equivalent", "")))
    return out


def applies(m: Mutant, root: Path) -> str:
    """Empty if ``m.find`` occurs exactly once in ``m.file`` under ``root``, else why not."""
    path = root / m.file
    if not path.is_file():
        return f"no file {m.file}"
    n = path.read_text().count(m.find)
    return "" if n == 1 else f"find occurs {n} times in {m.file} (needs exactly 1)"


def copy_tree(src: Path, dst: Path) -> None:
    """Mirror the files ``git ls-files`` lists under ``src`` (tracked, and untracked but not
    ignored) into ``dst``, keeping times (unchanged files keep their Numba caches); files in
    ``dst`` that ``src`` no longer lists are removed, caches and ``__pycache__`` kept."""
    names = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                            "--exclude-standard"], cwd=src, capture_output=True, check=True
                           ).stdout.decode().split("\0")
    names = {n for n in names if n and (src / n).is_file()}
    for name in names:
        a, b = src / name, dst / name
        if b.is_file() and b.stat().st_size == a.stat().st_size and \
                b.read_bytes() == a.read_bytes():
            continue
        b.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(a, b)
    for path in dst.rglob("*"):
        rel = path.relative_to(dst).as_posix()
        if path.is_file() and rel not in names and "__pycache__" not in rel \
                and path.suffix == ".py":
            path.unlink()


def pytest(tree: Path, tests: tuple[str, ...], timeout: float) -> str:
    """pytest's exit status on ``tests`` in ``tree`` as a string, or ``"timeout"``."""
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    cmd = ["nice", "-n", "10", sys.executable, "-m", "pytest", "-x", "-q",
           "-p", "no:cacheprovider", *tests]
    try:
        done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, timeout=timeout,
                              check=False)
    except subprocess.TimeoutExpired:
        return "timeout"
    return str(done.returncode)


def judge(detail: str) -> str:
    """Killed, survived or invalid from pytest's exit status (module docstring)."""
    if detail in ("1", "2", "timeout"):
        return KILLED
    return SURVIVED if detail == "0" else INVALID


def run_mutant(m: Mutant, tree: Path, timeout: float) -> Outcome:
    """Apply ``m`` to ``tree``, run its tests, restore the file (also on Ctrl-C)."""
    t0 = time.perf_counter()
    why_not = applies(m, tree)
    if why_not:
        return Outcome(m.id, m.file, INVALID, why_not, 0.0, m.why)
    path = tree / m.file
    original = path.read_text()
    stat = path.stat()
    try:
        path.write_text(original.replace(m.find, m.replace, 1))
        detail = pytest(tree, m.tests, timeout)
    finally:
        path.write_text(original)
        os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    status = judge(detail)
    if status == SURVIVED and m.equivalent:
        status, detail = EQUIVALENT, f"{detail}; equivalent: {m.equivalent}"
    return Outcome(m.id, m.file, status, detail, time.perf_counter() - t0, m.why)


def score(outcomes: list[Outcome]) -> dict:
    """Counts and ``killed / (killed + survived)`` (equivalent mutants, listed as such, left
    out)."""
    n = {s: sum(o.status == s for o in outcomes) for s in (KILLED, SURVIVED, INVALID, EQUIVALENT)}
    judged = n[KILLED] + n[SURVIVED]
    return {**n, "score": n[KILLED] / judged if judged else float("nan")}


def commit(root: Path) -> str:
    """HEAD of ``root``, with ``+dirty`` when the working tree differs from it."""
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                          text=True, check=False).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                           capture_output=True, text=True, check=False).stdout.strip()
    return head + ("+dirty" if dirty else "")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--list", type=Path, default=LIST, help="mutant list (TOML)")
    p.add_argument("--only", nargs="+", default=[], help="run only these mutant ids")
    p.add_argument("--workdir", type=Path,
                   default=Path(tempfile.gettempdir()) / "cotransport-mutation",
                   help="where the copy of the tree lives (kept between runs)")
    p.add_argument("--timeout", type=float, default=900.0, help="s per mutant's tests")
    p.add_argument("--out", type=Path, help="write the outcomes and the score as JSON here")
    p.add_argument("--merge", action="store_true",
                   help="with --out: replace only the outcomes of the mutants run in that file")
    p.add_argument("--check", action="store_true",
                   help="only check that every mutant applies to the working tree")
    p.add_argument("--no-baseline", action="store_true",
                   help="skip the run of the tests on the unmutated copy")
    args = p.parse_args()
    mutants = load(args.list)
    if args.only:
        unknown = set(args.only) - {m.id for m in mutants}
        if unknown:
            raise SystemExit(f"--only: unknown mutant ids {sorted(unknown)}")
        mutants = [m for m in mutants if m.id in args.only]
    if args.check:
        bad = [(m.id, applies(m, ROOT)) for m in mutants if applies(m, ROOT)]
        for mid, why in bad:
            print(f"{mid}: {why}")
        print(f"{len(mutants) - len(bad)} of {len(mutants)} mutants apply")
        raise SystemExit(1 if bad else 0)
    tree = args.workdir / "tree"
    tree.mkdir(parents=True, exist_ok=True)
    source = commit(ROOT)  # what the copy is of
    copy_tree(ROOT, tree)
    if not args.no_baseline:
        tests = tuple(dict.fromkeys(t for m in mutants for t in m.tests))
        t0 = time.perf_counter()
        status = pytest(tree, tests, args.timeout * 2)
        print(f"baseline: pytest exit {status} in {time.perf_counter() - t0:.0f} s "
              f"({len(tests)} test arguments)", flush=True)
        if status != "0":
            raise SystemExit("the targeted tests fail on the unmutated tree; fix that first")
    outcomes = []
    try:
        for k, m in enumerate(mutants):
            o = run_mutant(m, tree, args.timeout)
            outcomes.append(o)
            print(f"[{k + 1}/{len(mutants)}] {o.status:8s} {o.id} ({o.detail}, "
                  f"{o.seconds:.0f} s)", flush=True)
    except KeyboardInterrupt:
        print("interrupted: the copy is restored; the outcomes so far follow", flush=True)
    if args.merge and args.out and args.out.is_file():
        ran = {o.id for o in outcomes}
        old = [Outcome(**o) for o in json.loads(args.out.read_text())["outcomes"]]
        outcomes = [o for o in old if o.id not in ran] + outcomes
    result = {"commit": source, "list": str(args.list.resolve().relative_to(ROOT))
              if args.list.resolve().is_relative_to(ROOT) else str(args.list),
              **score(outcomes), "outcomes": [asdict(o) for o in outcomes]}
    s = score(outcomes)
    print(f"killed {s[KILLED]}, survived {s[SURVIVED]}, equivalent {s[EQUIVALENT]}, "
          f"invalid {s[INVALID]}: score {s['score']:.0%}")
    for o in outcomes:
        if o.status != KILLED:
            print(f"  {o.status}: {o.id} ({o.file}): {o.why or o.detail}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
