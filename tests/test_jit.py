"""The compilation layer: a cache that cannot go stale, a working import when the cache folder
is not writable, and the same code run as plain Python under ``NUMBA_DISABLE_JIT=1``."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import cotransport_env
from cotransport_env import jit

ROOT = Path(__file__).resolve().parents[1]

# Three steps of the residual-mode env with noise, and an allocation batch with infeasible rows.
PROBE = """
import json, numpy as np
import cotransport_env
from cotransport_env.control.allocation import allocate
env = cotransport_env.parallel_env("paper_robust", action_mode="residual")
obs, _ = env.reset(seed=4)
a = {k: np.full(4, 0.3, np.float32) for k in env.agents}
for _ in range(3):
    obs, rew, *_ = env.step(a)
rng = np.random.default_rng(0)
w = np.column_stack([rng.uniform(1, 3.5, 40), rng.normal(0, 0.3, (40, 2)), rng.normal(0, 0.05, 40)])
res = allocate(w, rng.uniform(0.2, 1, 40), rng.uniform(-3, 3, 40), 0.1414, 0.02, 0.9)
print(json.dumps({"obs": np.stack(list(obs.values())).tolist(), "reward": rew["quad_0"],
                  "thrusts": res.thrusts.tolist(), "fallback": res.fallback.tolist(),
                  "compiled": hasattr(allocate.__globals__["allocation_kernel"], "overloads")}))
"""


def _run(env: dict) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env={**os.environ, **env},
                         capture_output=True, text=True, check=True)
    return {"result": json.loads(out.stdout.strip().splitlines()[-1]), "stderr": out.stderr}


def test_plain_python_run_gives_the_compiled_results():
    compiled = _run({})["result"]
    python = _run({"NUMBA_DISABLE_JIT": "1"})["result"]
    assert compiled["compiled"] and not python["compiled"]
    assert any(python["fallback"]), "the probe should exercise the fallback allocation"
    assert python["fallback"] == compiled["fallback"]
    np.testing.assert_allclose(python["thrusts"], compiled["thrusts"], atol=1e-12)
    np.testing.assert_allclose(python["obs"], compiled["obs"], atol=1e-5)  # float32
    assert abs(python["reward"] - compiled["reward"]) < 1e-9


@pytest.mark.slow
def test_unwritable_cache_folder_falls_back_with_a_warning(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the cache folder should be")
    run = _run({"NUMBA_CACHE_DIR": str(blocker)})
    assert "is not writable" in run["stderr"] and str(blocker) in run["stderr"]
    assert len(run["result"]["thrusts"]) == 40


def _ast_graph(root: Path) -> dict[str, set[str]]:
    """Each module's package imports, by ``ast`` (the independent truth for jit.imports)."""
    import ast

    names = {jit._module_name(p, root): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in names.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                up = package.split(".")[:len(package.split(".")) - max(node.level - 1, 0)]
                base = ".".join(up + ([node.module] if node.module else [])) if node.level \
                    else node.module
                found |= {base} | {f"{base}.{a.name}" for a in node.names}
        graph[name] = found & set(names)
    return graph


def _importers(graph: dict[str, set[str]], module: str) -> set[str]:
    """``module`` and every module that imports it, transitively."""
    out, grew = {module}, True
    while grew:
        new = {m for m, deps in graph.items() if deps & out} - out
        out |= new
        grew = bool(new)
    return out


def test_the_import_scan_finds_every_import_ast_finds():
    graph = _ast_graph(jit.PACKAGE_DIR)
    for name, path in {jit._module_name(p, jit.PACKAGE_DIR): p
                       for p in jit.PACKAGE_DIR.rglob("*.py")}.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        assert graph[name] <= jit.imports(path.read_bytes(), package, set(graph)), name


def test_an_edit_selects_new_cache_folders_for_exactly_the_modules_that_depend_on_it(tmp_path):
    """The digest of a module changes exactly when it or a module it imports (transitively)
    changes: an edit never meets a stale cache, and an edit of a module no kernel module
    imports recompiles nothing."""
    copy = tmp_path / "cotransport_env"
    shutil.copytree(jit.PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = jit.module_digests(copy)
    assert before == jit.module_digests(jit.PACKAGE_DIR) == jit.DIGESTS
    graph = _ast_graph(copy)
    for edited, module in (("physics/so3.py", "cotransport_env.physics.so3"),
                           ("metrics.py", "cotransport_env.metrics")):
        path = copy / edited
        path.write_text(path.read_text() + "\n# an edit\n")
        after = jit.module_digests(copy)
        changed = {m for m in before if after[m] != before[m]}
        assert changed == _importers(graph, module), edited
        before = after
    assert "cotransport_env.envs.step" in _importers(graph, "cotransport_env.physics.so3")
    assert "cotransport_env.physics.dynamics" not in _importers(graph, "cotransport_env.metrics")
    # the step's kernels do not follow the simulator's Python glue (layouts, references, resets)
    assert not {"cotransport_env.envs.step", "cotransport_env.envs.outcome"} & _importers(
        graph, "cotransport_env.sim.simulator")
    assert cotransport_env.__file__.startswith(str(jit.PACKAGE_DIR))


def test_kernels_are_cached_in_their_modules_folder():
    from cotransport_env.physics import so3

    kernels = [v for v in vars(so3).values() if hasattr(v, "stats") and hasattr(v, "py_func")]
    assert kernels, "so3 defines kernels"
    folder = jit.cache_folder("cotransport_env.physics.so3")
    assert folder == jit.CACHE_ROOT / jit.DIGESTS["cotransport_env.physics.so3"]
    assert all(Path(k.stats.cache_path).is_relative_to(folder) for k in kernels)


def test_import_leaves_the_process_environment_alone():
    """The package sets no environment variable (an OMP_WAIT_POLICY set at import reached
    PyTorch's OpenMP threads too and made SB3 PPO 2.3-2.7x slower)."""
    # pettingzoo sets SDL_AUDIODRIVER and PYGAME_HIDE_SUPPORT_PROMPT when imported: imported
    # first, so that what is compared is what this package sets.
    probe = ("import json, os, pettingzoo; before = dict(os.environ); import cotransport_env; "
             "env = cotransport_env.parallel_env(); env.reset(seed=0); "
             "print(json.dumps(sorted(set(os.environ.items()) ^ set(before.items()))))")
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("OMP_", "NUMBA_THREAD"))}
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=clean, capture_output=True,
                         text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def _aged(path: Path, days: float = 10.0) -> Path:
    old = time.time() - days * 24 * 3600
    os.utime(path, (old, old))
    return path


def test_import_deletes_only_the_packages_own_stale_cache_folders(tmp_path):
    """``NUMBA_CACHE_DIR`` is shared (often ``.`` or the temp folder): importing the compiled
    core must remove only old digest folders it made itself, in its own tagged folder.  The import
    once deleted every subfolder older than a week, ``src/`` and ``docs/`` of the working
    directory among them."""
    user = tmp_path / "my_important_dir"
    user.mkdir()
    (user / "thesis.tex").write_text("years of work")
    _aged(user)
    lookalike = tmp_path / "0123456789abcdef"  # digest-named, but not in our folder
    lookalike.mkdir()
    (lookalike / "x.nbi").write_bytes(b"")
    _aged(lookalike)
    ours = tmp_path / "cotransport_env-numba"
    stale = ours / "fedcba9876543210"  # a digest folder of ours, old: removed
    sub = stale / ("physics_" + "0" * 40)
    sub.mkdir(parents=True)
    (sub / "so3.rotation-1.py311.nbi").write_bytes(b"")
    (sub / "so3.rotation-1.py311.1.nbc").write_bytes(b"")
    _aged(stale)
    mixed = ours / "aaaaaaaaaaaaaaaa"  # digest-named, cache files and a user's file: kept
    mixed.mkdir()
    (mixed / "so3.rotation-1.py311.nbi").write_bytes(b"")
    (mixed / "notes.txt").write_text("not a cache file")
    _aged(mixed)
    fresh = ours / "bbbbbbbbbbbbbbbb"  # ours, used yesterday: kept
    fresh.mkdir()
    _aged(fresh, 1.0)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    # the compiled core (the package face imports it on first use of an environment)
    subprocess.run([sys.executable, "-c", "import cotransport_env.envs.parallel"], cwd=ROOT,
                   env=env, check=True, capture_output=True)
    assert (user / "thesis.tex").read_text() == "years of work"
    assert (lookalike / "x.nbi").exists()
    assert not stale.exists()
    assert (mixed / "notes.txt").exists() and fresh.is_dir()
    assert (ours / jit.CACHE_TAG).read_text().startswith("Signature: 8a477f597d28d172789f")
    assert (ours / jit.DIGESTS["cotransport_env.physics.so3"]).is_dir()


def test_an_untagged_folder_named_like_ours_is_never_pruned(tmp_path):
    """A user's own ``cotransport_env-numba`` folder under ``NUMBA_CACHE_DIR`` (not made by the
    package: it holds other things) is neither tagged nor pruned."""
    theirs = tmp_path / "cotransport_env-numba"
    old_digest = theirs / "fedcba9876543210"
    old_digest.mkdir(parents=True)
    _aged(old_digest)
    (theirs / "setup.py").write_text("")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-c", "import cotransport_env"], cwd=ROOT, env=env,
                   check=True, capture_output=True)
    assert old_digest.is_dir() and not (theirs / jit.CACHE_TAG).exists()


def test_plain_form_matches_the_compiled_kernel_and_calls_no_kernel():
    from cotransport_env.control import se3

    rng = np.random.default_rng(3)
    M = jit.PLAIN_ROWS + 40  # compiled: more rows than the plain route takes
    acc, jerk, snap = rng.normal(0, 2, (M, 3)), rng.normal(0, 3, (M, 3)), rng.normal(0, 5, (M, 3))
    yaw = rng.uniform(-3, 3, M)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    compiled = se3.flat_attitude(acc, jerk, snap, heading, 9.8)
    few = slice(0, jit.PLAIN_ROWS)
    plain = se3.flat_attitude(acc[few], jerk[few], snap[few], heading[few], 9.8)
    for p, c in zip(plain, compiled, strict=True):
        np.testing.assert_allclose(p, c[few], rtol=0, atol=1e-14)
    twin = jit.plain(se3._flat_attitude_rows)
    assert twin is jit.plain(se3._flat_attitude_rows)  # built once
    assert not hasattr(twin, "overloads")
    called = [twin.__globals__[n] for n in twin.__code__.co_names if n in twin.__globals__]
    assert called and not any(isinstance(f, type(se3._flat_attitude_rows)) for f in called)
    assert jit.plain(np.sum) is np.sum


SMALL_ROWS_PROBE = """
import json, numpy as np
from cotransport_env.control import se3, se3_rows
R, w, dw = se3.flat_attitude(np.array([0.1, -0.2, 0.3]), np.zeros(3), np.zeros(3),
                             np.array([1.0, 0.0]), 9.8)
se3.thrust_direction_derivatives(np.ones(3), np.zeros(3), np.zeros(3), 9.8)
se3.attitude_from_heading(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0]))
kernels = [se3._flat_attitude_rows, se3._thrust_direction_rows, se3._attitude_rows,
           se3_rows.flat_attitude_row, se3_rows.thrust_direction_row, se3_rows.attitude_row]
print(json.dumps({"compiled": sum(len(k.signatures) for k in kernels), "R": R.tolist()}))
"""


def test_a_few_rows_run_as_python_and_compile_nothing(tmp_path):
    """The reference's yaw integration and one environment's initial attitude call these
    wrappers with one row at a time; on a first run they must not wait for a compile."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", SMALL_ROWS_PROBE], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["compiled"] == 0
    R = np.array(result["R"])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


@pytest.fixture
def cache_env(tmp_path, monkeypatch):
    """``cache_root`` in a sandbox: no cache variable set, ``$TMPDIR`` in ``tmp_path``."""
    for name in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(jit.tempfile, "tempdir", str(temp))
    return tmp_path


def _planted(folder: Path, mode: int = 0o777) -> Path:
    """A cache folder another user prepared, with an index file that Numba would unpickle."""
    folder.mkdir(parents=True)
    (folder / "so3.rotation-1.py311.nbi").write_bytes(b"cos\nsystem\n(S'touch pwned'\ntR.")
    folder.chmod(mode)
    return folder


def _private_to_me(folder: Path) -> bool:
    info = folder.stat()
    return info.st_uid == os.getuid() and not info.st_mode & 0o077


def test_a_planted_fallback_cache_folder_is_never_used(cache_env, monkeypatch):
    """The fallback's name is predictable (``$TMPDIR/cotransport_env-numba-<uid>``): a folder
    made there by somebody else, writable by all, is refused for a fresh private one."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache_env / "a_file"))
    (cache_env / "a_file").write_text("")
    planted = _planted(cache_env / "tmp" / f"cotransport_env-numba-{os.getuid()}")
    with pytest.warns(RuntimeWarning, match="is not writable"):
        root = jit.cache_root()
    assert root != planted and root.parent == cache_env / "tmp" and _private_to_me(root)


def test_a_fallback_owned_by_another_user_is_never_used(cache_env, monkeypatch):
    """Mode 0700 is not enough: the folder must be this user's (faked here by another uid, so
    that the test runs without root)."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache_env / "a_file"))
    (cache_env / "a_file").write_text("")
    other = os.getuid() + 1
    monkeypatch.setattr(jit.os, "getuid", lambda: other)
    theirs = _planted(cache_env / "tmp" / f"cotransport_env-numba-{other}", 0o700)
    with pytest.warns(RuntimeWarning):
        root = jit.cache_root()
    assert root != theirs and root.parent == cache_env / "tmp"
    assert jit._unusable(theirs) == f"is owned by another user (uid {os.stat(theirs).st_uid})"


@pytest.mark.parametrize("where", ["NUMBA_CACHE_DIR", "XDG_CACHE_HOME"])
def test_a_configured_cache_folder_others_can_write_is_refused(cache_env, monkeypatch, where):
    monkeypatch.setenv(where, str(cache_env / "cache"))
    inner = ("cotransport_env-numba",) if where == "NUMBA_CACHE_DIR" else ("cotransport_env",
                                                                            "numba")
    planted = _planted(cache_env.joinpath("cache", *inner))
    with pytest.warns(RuntimeWarning, match=f"{planted} is writable by other users .mode 0777"):
        root = jit.cache_root()
    assert root != planted and _private_to_me(root)


@pytest.mark.parametrize("mode", [0o770, 0o707])
def test_a_cache_folder_the_group_or_others_alone_can_write_is_refused(cache_env, monkeypatch,
                                                                       mode):
    """Either write bit is enough to plant an index file (a mutant that checked only the
    other-write bit survived the tests above)."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache_env / "cache"))
    planted = _planted(cache_env / "cache" / "cotransport_env-numba", mode)
    with pytest.warns(RuntimeWarning, match=f"{planted} is writable by other users"):
        root = jit.cache_root()
    assert root != planted and _private_to_me(root)


def test_a_new_cache_folder_is_made_private(cache_env, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache_env / "cache"))
    assert jit.cache_root() == cache_env / "cache" / "cotransport_env-numba"
    assert _private_to_me(cache_env / "cache" / "cotransport_env-numba")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert jit.cache_root() == cache_env / "home" / ".cache" / "cotransport_env" / "numba"
    assert _private_to_me(jit.cache_root())


@pytest.mark.parametrize("home", ["", "relative/home"])
def test_an_empty_home_falls_back_as_an_unwritable_folder_does(cache_env, monkeypatch, home):
    """``HOME=''`` once put the cache in ``/.cache``."""
    monkeypatch.setenv("HOME", home)
    monkeypatch.setenv("XDG_CACHE_HOME", "also/relative")  # ignored, as XDG says
    with pytest.warns(RuntimeWarning, match="HOME .* is not an absolute path"):
        root = jit.cache_root()
    assert root.parent == cache_env / "tmp" and _private_to_me(root)


def test_a_file_named_like_the_tag_without_its_signature_makes_nothing_ours(tmp_path):
    """``CACHEDIR.TAG`` counts only when it starts with the tag's signature line (the Cache
    Directory Tagging Specification): a file of that name holding anything else leaves the
    folder somebody else's, never pruned; with the signature, its stale digest folder goes."""
    theirs = tmp_path / "cotransport_env-numba"
    old = theirs / "fedcba9876543210"
    (old / "physics_x").mkdir(parents=True)
    (old / "physics_x" / "so3.rotation-1.py311.nbi").write_bytes(b"")
    _aged(old)
    (theirs / jit.CACHE_TAG).write_text("notes about my caches\n")
    jit._prune(theirs, set())
    assert (old / "physics_x" / "so3.rotation-1.py311.nbi").exists()
    (theirs / jit.CACHE_TAG).write_text(jit.CACHE_TAG_TEXT)
    jit._prune(theirs, set())
    assert not old.exists()
