"""The evaluation's worker processes (``train.evaluation.flights``): the same numbers as one
process, and the auto rule that decides when to start them."""

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import train.evaluation.flights as flights
from baselines.integral import IntegralWrenchController
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.package_data import MODEL_DIR
from train.evaluate import main
from train.evaluation.flights import (
    AUTO_MAX_JOBS,
    AUTO_MIN_WORK,
    available_cpus,
    resolve_jobs,
    start_worker,
)
from train.evaluation.options import parse_args
from train.evaluation.run import evaluation_work, prepare
from train.evaluation.scoring import evaluate_suite
from train.evaluation.suite import scenario_suite


def test_two_workers_give_the_results_of_one_process(tmp_path):
    """Every number of results.json (per-episode metrics, summaries, paired comparisons) is
    equal, bit for bit; only the wall times differ."""
    common = ["--scenario", "paper_robust", "--scenario", "hard", "--policy", "controller",
              "--policy", "residual", "--episodes", "2", "--steps", "30", "--no-plots",
              "--no-progress-bar"]
    got = {}
    for jobs in (1, 2):
        main(common + ["--jobs", str(jobs), "--out", str(tmp_path / f"j{jobs}")])
        record = json.loads((tmp_path / f"j{jobs}" / "results.json").read_text())
        assert record["jobs"] == jobs  # the worker count used (an explicit one as given)
        got[jobs] = record["results"]
    assert list(got[1]) == list(got[2]) == ["paper_robust", "hard"]
    for cell, one in got[1].items():
        two = got[2][cell]
        assert list(one["summary"]) == list(two["summary"]) == ["controller", "residual"]
        for key in one:
            if key != "wall_s":
                assert one[key] == two[key], (cell, key)


def test_auto_uses_workers_only_for_large_evaluations():
    assert resolve_jobs(0, AUTO_MIN_WORK - 1, 100) == 1
    assert resolve_jobs(0, AUTO_MIN_WORK, 1) == 1  # one run: nothing to share
    assert resolve_jobs(0, AUTO_MIN_WORK, 100) == max(1, min(available_cpus(), AUTO_MAX_JOBS))
    assert resolve_jobs(0, AUTO_MIN_WORK, 2) == max(1, min(available_cpus(), 2))
    assert resolve_jobs(3, 0, 1) == 3  # an explicit count is used as given
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="jobs"):
            resolve_jobs(bad, AUTO_MIN_WORK, 100)


def test_the_default_run_is_large_and_a_test_run_is_not():
    """The default run (three suites, 50 episodes, every policy) is past the threshold; a run
    of the size the tests use is far below it, so it stays in one process."""
    args = parse_args([])
    suites, policies, _, _ = prepare(args)
    assert evaluation_work(args, suites, len(policies)) >= 10 * AUTO_MIN_WORK
    small = parse_args(["--suite", "paper", "--episodes", "2", "--steps", "50"])
    suites, policies, _, _ = prepare(small)
    assert evaluation_work(small, suites, len(policies)) < AUTO_MIN_WORK / 100


def test_negative_jobs_is_refused_before_anything_flies(tmp_path):
    with pytest.raises(ValueError, match="--jobs -1; allowed: an integer >= 0"):
        main(["--scenario", "paper_8quad", "--jobs", "-1", "--out", str(tmp_path)])


def test_auto_starts_no_more_workers_than_runs(monkeypatch):
    monkeypatch.setattr(flights, "available_cpus", lambda: 8)
    assert resolve_jobs(0, AUTO_MIN_WORK, 3) == 3
    assert resolve_jobs(0, AUTO_MIN_WORK, 100) == AUTO_MAX_JOBS


def test_runs_keep_the_callers_order_whatever_order_they_finish_in():
    """The first policy's run finishes last (its factory waits); the results still list the
    policies in the order given, as one process would."""
    def slow(cfg):
        time.sleep(1.0)
        return DistributedWrenchController.from_config(cfg)

    policies = {"controller": slow, "integral": IntegralWrenchController.from_config}
    with warnings.catch_warnings(), ThreadPoolExecutor(
            2, initializer=start_worker, initargs=(lambda: policies,)) as pool:
        results, runs = evaluate_suite(scenario_suite(["paper_8quad"], 1), policies, steps=5,
                                       progress=False, pool=pool)
    assert list(runs["paper_8quad"]) == ["controller", "integral"]
    assert list(results["paper_8quad"]["summary"]) == ["controller", "integral"]


KILLED_PROBE = """
import sys, time
from train.evaluation.flights import worker_pool
pool = worker_pool(2, dict)
futures = [pool.submit(time.sleep, 120) for _ in range(2)]
time.sleep(3)  # both workers started and busy
print(" ".join(str(p) for p in pool._processes), flush=True)
time.sleep(120)
"""


def test_workers_exit_when_the_evaluation_is_killed():
    """A killed evaluation (SIGKILL: no clean-up runs) leaves no worker flying on."""
    root = Path(__file__).resolve().parents[1]
    probe = subprocess.Popen([sys.executable, "-c", KILLED_PROBE], cwd=root,
                             stdout=subprocess.PIPE, text=True)
    workers = [int(p) for p in probe.stdout.readline().split()]
    assert len(workers) == 2
    probe.send_signal(signal.SIGKILL)
    probe.wait()

    def alive(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().split()[2] != "Z"
        except FileNotFoundError:
            return False

    deadline = time.monotonic() + 15
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(alive(p) for p in workers)


def _workers(pid: int) -> list[int]:
    """The spawned pool workers of process ``pid`` (not multiprocessing's resource tracker)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            children = [int(c) for c in f.read().split()]
        return [c for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
    except FileNotFoundError:
        return []


@pytest.mark.slow
def test_ctrl_c_stops_an_evaluation_with_workers_in_one_line(tmp_path):
    """SIGINT to the terminal's process group on ``--jobs 2`` took 79 s to exit and ended in
    a KeyboardInterrupt traceback (rc -2).  Here the runs left would fly for many minutes;
    the bound below is a safety stop of the test, not a measured speed."""
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [sys.executable, "train/evaluate.py", "--scenario", "paper_8quad", "--scenario",
         "paper_robust", "--policy", "controller", "--policy", "integral", "--episodes", "400",
         "--jobs", "2", "--no-plots", "--no-progress-bar", "--out", str(tmp_path / "o")],
        cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, env=dict(os.environ, PYTHONPATH=str(root)))
    try:
        deadline = time.monotonic() + 300
        while len(_workers(proc.pid)) < 2:  # the workers are up (everything was checked)
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.2)
        workers = _workers(proc.pid)
        time.sleep(5.0)  # inside their first runs
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C does: the whole foreground group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == ("evaluate.py: interrupted (SIGINT); no table or "
                                            "results were written")
    assert "Traceback" not in err
    assert not any(os.path.exists(f"/proc/{w}") and open(f"/proc/{w}/stat").read().split()[2]
                   != "Z" for w in workers)


WORKER = """
import pickle, sys
import numpy as np
build = pickle.loads(sys.stdin.buffer.read())
policies = build()
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_DIM
cfg = load_config("paper_robust")
obs = np.random.default_rng(0).normal(scale=0.05, size=(8, OBS_DIM))
obs[:, 6:15] = np.eye(3).ravel()
obs[:, 29:32], obs[:, 32], obs[:, 33:36], obs[:, 39] = (0.5, 1.0, 0.0), 2.0, (0.17, 0.17, 0.34), 8
acts = {n: policies[n](cfg).act(obs) for n in ("z", "n")}
print("torch" in sys.modules, float(np.abs(acts["z"] - acts["n"]).max()))
"""


def test_a_worker_flies_a_zip_as_its_npz_without_torch():
    """The evaluation's workers get the residual actors the parent read: a worker flying an
    SB3 zip imports no torch and loads no PPO (issue 29 item 5: a zip evaluated 5-10x slower
    than its .npz), and acts exactly as the .npz does."""
    import pickle
    from functools import partial

    from train.evaluation.run import policy_factories

    root = Path(__file__).resolve().parents[1]
    args = parse_args(["--scenario", "paper_robust", "--policy", "controller", "--extra-model",
                       f"z={MODEL_DIR / 'residual.zip'}", "--extra-model",
                       f"n={MODEL_DIR / 'residual.npz'}"])
    loaded = {}
    prepare(args, loaded)
    assert set(loaded) == {"z", "n"}
    out = subprocess.run([sys.executable, "-c", WORKER], input=pickle.dumps(
        partial(policy_factories, args, loaded)), capture_output=True, check=True,
        env={**__import__("os").environ, "PYTHONPATH": str(root)})
    torch, diff = out.stdout.decode().split()
    assert torch == "False", "the worker imported torch to read the zip"
    assert float(diff) == 0.0
