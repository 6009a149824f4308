"""One run per run folder (issue 19, item 2): a folder another process holds is refused with a
message naming that process, by every training script; the lock dies with its process."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from train.common import UsageError
from train.runs import folder as run_folder

ROOT = Path(__file__).resolve().parents[1]
HOLD = ("import sys, time\n"
        "from pathlib import Path\n"
        "from train.runs.folder import lock_run_dir\n"
        "lock_run_dir(Path(sys.argv[1]))\n"
        "print('locked', flush=True)\n"
        "time.sleep(600)\n")


@pytest.fixture
def held(tmp_path):
    """A run folder locked by another live process; yields (folder, that process's pid)."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(run)], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.stdout.readline().strip() == "locked"
    yield run, proc.pid
    proc.kill()
    proc.wait()


def _refused(call, run, pid):
    with pytest.raises(UsageError, match=rf"{run}.* is in use by another run \(pid {pid}\)"):
        call()


def test_ppo_residual_refuses_a_folder_in_use(held):
    from train import ppo_residual

    run, pid = held
    _refused(lambda: ppo_residual.main(["--run-dir", str(run), "--total-timesteps", "64",
                                        "--no-progress-bar"]), run, pid)
    _refused(lambda: ppo_residual.main(["--run-dir", str(run), "--overwrite",
                                        "--total-timesteps", "64"]), run, pid)
    _refused(lambda: ppo_residual.main(["--resume", str(run)]), run, pid)
    assert sorted(p.name for p in run.iterdir()) == [run_folder.LOCK_FILE]


def test_ars_refuses_a_folder_in_use(held):
    from train import ars_residual

    run, pid = held
    _refused(lambda: ars_residual.main(["--run-dir", str(run), "--iterations", "1"]), run, pid)
    _refused(lambda: ars_residual.main(["--resume", str(run)]), run, pid)


def test_marl_refuses_a_folder_in_use(held):
    pytest.importorskip("torch")
    from train import ippo

    run, pid = held
    _refused(lambda: ippo.main(["--run-dir", str(run), "--total-timesteps", "64"]), run, pid)


def test_the_lock_dies_with_its_process(held):
    """A holder killed by SIGKILL leaves no stale lock: the folder is usable at once."""
    run, pid = held
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while True:
        try:
            run_folder.lock_run_dir(run)
            break
        except UsageError:
            assert time.monotonic() < deadline
            time.sleep(0.05)
    assert (run / run_folder.LOCK_FILE).read_text().strip() == str(os.getpid())
    run_folder.release_run_locks()


def test_a_folder_holding_only_its_lock_file_counts_as_empty(tmp_path):
    run = tmp_path / "run"
    run_folder.lock_run_dir(run)
    try:
        run_folder.clear_run_dir(run, overwrite=False)  # no error: only the lock is there
        (run / "state.json").write_text("{}")
        with pytest.raises(UsageError, match="already exists and is not empty"):
            run_folder.clear_run_dir(run, overwrite=False)
    finally:
        run_folder.release_run_locks()


@pytest.mark.slow
def test_two_runs_started_together_on_one_folder(tmp_path):
    """Two real CLI runs at the same moment: exactly one trains, the other is refused."""
    run = tmp_path / "run"
    cmd = [sys.executable, "train/ppo_residual.py", "--run-dir", str(run), "--config", "hard",
           "--mixture", "none", "--num-envs", "1",
           "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1", "--eval-episodes", "1",
           "--eval-steps", "10", "--total-timesteps", "64", "--teacher", "none",
           "--no-progress-bar"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen(cmd + ["--seed", str(s)], cwd=ROOT, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for s in (0, 1)]
    results = [(p.wait(timeout=600), p.communicate()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    refused = next(err for code, (_, err) in results if code == 2)
    assert "is in use by another run (pid" in refused
