"""An installed wheel works outside the clone (issue 35 item 0): built from the sources, installed
into a fresh venv, it runs the demo and ``parallel_env("paper_robust")`` from an empty folder,
and finds its scenarios, suites, tuned gains and shipped policy in the installed package.

Slow (a build, a venv and a cold Numba compile in that venv's cache); ``.ci/run`` runs it."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("cotransport_env", "baselines", "train", "pyproject.toml", "README.md")
"""What setuptools reads to build the wheel (copied, so that the build writes nothing into the
clone)."""

pytestmark = pytest.mark.slow

CHECK = """
import json
import numpy as np
import cotransport_env
from cotransport_env.package_data import CONFIG_DIR, MODEL_DIR
from train.evaluation.options import DEFAULT_MODEL
from train.evaluation.suite import suite_names
from train.tune_integral import load_gains
from baselines.residual import ResidualPolicy

env = cotransport_env.parallel_env("paper_robust")
obs, _ = env.reset(seed=0)
obs, rew, term, trunc, _ = env.step({a: np.zeros(4, np.float32) for a in env.agents})
policy = ResidualPolicy.load(DEFAULT_MODEL, env.config)
print(json.dumps({"file": cotransport_env.__file__, "agents": len(env.agents),
                  "obs": len(obs), "configs": str(CONFIG_DIR), "model": str(DEFAULT_MODEL),
                  "suites": suite_names(), "gains": str(load_gains()),
                  "policy": type(policy).__name__}))
"""


def _clean_env(tmp_path: Path) -> dict:
    """The environment of a user's shell: no PYTHONPATH into the clone, a cache of its own."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return env | {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "MPLBACKEND": "Agg"}


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    """A fresh venv (system site-packages for the dependencies) with the wheel installed."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for name in SOURCES:
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy2
        copy(ROOT / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")}
                                         if (ROOT / name).is_dir() else {}))
    # the installed setuptools if there is one (no download), else pip's isolated build
    isolation = ["--no-build-isolation"] if importlib.util.find_spec("setuptools") else []
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-q", "-w",
                    str(tmp / "dist"), str(src)], check=True, cwd=tmp)
    (wheel,) = (tmp / "dist").glob("cotransport_env-*.whl")
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(tmp / "venv")],
                   check=True)
    subprocess.run([str(tmp / "venv" / "bin" / "python"), "-m", "pip", "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, cwd=tmp)
    return tmp / "venv"


def test_the_wheel_ships_the_run_time_data_and_not_the_training_runs(venv):
    (wheel,) = (venv.parent / "dist").glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    data = "cotransport_env/data/"
    for path in ROOT.joinpath(data, "configs").rglob("*.yaml"):
        assert path.relative_to(ROOT).as_posix() in names
    for shipped in ("models/residual_stress.npz", "models/residual_stress_args.json",
                    "models/residual.zip", "models/marl/mappo_thrust.pt"):
        assert data + shipped in names
    left_out = [n for n in names if n.startswith(data + "models/")
                and n.endswith((".csv", ".png", "results.json"))]
    assert not left_out, left_out


def test_the_installed_wheel_runs_outside_the_clone(venv, tmp_path):
    python = str(venv / "bin" / "python")
    env = _clean_env(tmp_path)
    work = tmp_path / "empty"
    work.mkdir()
    out = subprocess.run([python, "-c", CHECK], cwd=work, env=env, capture_output=True,
                         text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    site = str(venv / "lib")
    assert got["file"].startswith(site), got["file"]  # the wheel's copy, not the clone's
    assert got["configs"].startswith(site) and got["model"].startswith(site)
    assert got["agents"] == got["obs"] == 8  # paper_robust: the ring of eight
    assert set(got["suites"]) >= {"paper", "generalisation", "stress"}
    assert got["policy"] == "ResidualPolicy"

    demo = subprocess.run([str(venv / "bin" / "cotransport-demo"), "--steps", "20", "--no-plot",
                           "--out", "demo"], cwd=work, env=env, capture_output=True, text=True,
                          timeout=1800)
    assert demo.returncode == 0, demo.stderr[-3000:]
    summary = json.loads((work / "demo" / "summary.json").read_text())
    assert summary["config"] == "paper_8quad" and summary["steps"] == 20
