"""Training-run faults (issue 12, items 4-6, 10 and the unclear CLI errors): a real tiny run
killed by SIGKILL, SIGTERM and SIGINT resumes from its last checkpoint with a clean curve;
bad options and damaged run folders are refused with one line naming them."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from cotransport_env.config import ConfigError
from train import ppo_residual
from train.common import UsageError
from train.ppo import options as ppo_options
from train.runs import folder as run_folder

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--teacher", "none", "--saturation-gated", "--residual-scale", "0.1",  # session 12's
         "--config", "hard", "--mixture", "none", "--num-envs", "2", "--n-steps", "64",
         "--batch-size", "256", "--n-epochs", "2",
         "--eval-freq", "1000", "--eval-episodes", "1", "--eval-steps", "40",
         "--no-progress-bar"]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _state(run):
    return json.loads((run / "state.json").read_text())


def _curve(run):
    lines = (run / "curve.csv").read_text().splitlines()
    assert lines[0] == run_folder.CURVE_HEADER
    return [[float(x) for x in line.split(",")] for line in lines[1:]]


def _zip_timesteps(path):
    from stable_baselines3 import PPO

    return PPO.load(str(path), device="cpu").num_timesteps


def _temporaries(run):
    return [p.name for p in run.rglob("*.tmp")]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "run"
    # no critic warm-up: the actor trains from the first update, so the checkpoints differ
    ppo_residual.main(["--total-timesteps", "2500", "--run-dir", str(run), "--critic-warmup",
                       "0"] + SMALL)
    return run


@pytest.fixture
def run_copy(finished_run, tmp_path):
    shutil.copytree(finished_run, tmp_path / "run")
    return tmp_path / "run"


# --- real runs killed by signals --------------------------------------------------------------

def _train_until_validated(run, rows):
    """Start a long CLI run; return the process once ``curve.csv`` has ``rows`` rows."""
    proc = subprocess.Popen(
        [sys.executable, "train/ppo_residual.py", "--total-timesteps", "100000000",
         "--run-dir", str(run)] + SMALL, cwd=ROOT, env=ENV,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while not ((run / "curve.csv").exists() and len(_curve(run)) >= rows):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no validation rows in time"
        time.sleep(0.05)
    return proc


@pytest.mark.parametrize("signum, status", [
    pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow),
    pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),
    pytest.param(signal.SIGKILL, -signal.SIGKILL, marks=pytest.mark.slow),
])
def test_killed_run_resumes_from_its_last_checkpoint(tmp_path, signum, status):
    run = tmp_path / "run"
    proc = _train_until_validated(run, 2)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    state = _state(run)
    saved = state["num_timesteps"]
    # the checkpoint state.json describes is the one on disk: nothing before it is lost
    assert _zip_timesteps(run / "last.zip") == saved
    if signum != signal.SIGKILL:
        assert saved >= state["last_eval"] and "saving the last checkpoint" in err
        assert state["wall_s"] > 0
    rows = _curve(run)
    assert len({r[0] for r in rows}) == len(rows) and rows[-1][0] <= saved
    (run / ".last.zip.stale123.tmp").write_bytes(b"partial")  # as a kill mid-write leaves
    wall_before = state["wall_s"]

    ppo_residual.main(["--resume", str(run), "--total-timesteps", str(saved + 2000)])
    state = _state(run)
    assert state["resumes"] == 1 and state["num_timesteps"] >= saved + 2000
    assert state["wall_s"] > wall_before
    after = _curve(run)
    steps = [r[0] for r in after]
    assert steps == sorted(set(steps)), "duplicate or unordered curve rows"
    assert after[: len(rows)] == rows and len(after) > len(rows)
    walls = [r[1] for r in after]
    assert walls == sorted(walls) and walls[len(rows)] >= wall_before, "wall clock restarted"
    assert not _temporaries(run)


def test_curve_repair_after_a_kill(tmp_path):
    """Rows past the checkpoint, repeated rows and a half-written line go; the checkpoint's
    own row (kept in state.json) comes back."""
    curve = tmp_path / "curve.csv"
    curve.write_text(run_folder.CURVE_HEADER + "\n1000,1.0,0.5,0.6\n1000,1.0,0.5,0.6\n"
                     "3000,3.0,0.3,0.6\n40")
    run_folder.repair_curve(curve, 2000, "2000,2.0,0.4,0.6")
    assert curve.read_text().splitlines()[1:] == ["1000,1.0,0.5,0.6", "2000,2.0,0.4,0.6"]


def test_curve_repair_keeps_the_checkpoints_own_timestep(tmp_path):
    """The contract at its boundary: only *later* timesteps than the checkpoint go, so a row
    at the checkpoint's step stays when ``state.json`` kept no row (a run folder from before
    ``curve_row``), and the kept row, when there is one, replaces it; the first of repeated
    rows is kept, a missing file starts from the header, and a clean file is not rewritten."""
    curve = tmp_path / "curve.csv"
    rows = ["1000,1.0,0.5,0.6", "2000,2.0,0.4,0.6", "2000,2.5,0.1,0.1", "2001,2.1,0.4,0.6"]
    curve.write_text("\n".join([run_folder.CURVE_HEADER, *rows, "1500,1.5,0.4"]) + "\n")
    run_folder.repair_curve(curve, 2000, None)
    assert curve.read_text().splitlines() == [run_folder.CURVE_HEADER, *rows[:2]]
    run_folder.repair_curve(curve, 2000, "2000,2.2,0.3,0.6")
    assert curve.read_text().splitlines()[1:] == [rows[0], "2000,2.2,0.3,0.6"]
    mtime = curve.stat().st_mtime_ns
    os.utime(curve, ns=(mtime - 10**9, mtime - 10**9))
    run_folder.repair_curve(curve, 2000, "2000,2.2,0.3,0.6")
    assert curve.stat().st_mtime_ns == mtime - 10**9
    fresh = tmp_path / "new.csv"
    run_folder.repair_curve(fresh, 0, None)
    assert fresh.read_text() == run_folder.CURVE_HEADER + "\n"


# --- the run folder ---------------------------------------------------------------------------

def test_existing_run_dir_needs_resume_or_overwrite(run_copy):
    before = (run_copy / "args.json").read_bytes()
    with pytest.raises(UsageError, match=r"already exists.*--resume .*--overwrite"):
        ppo_residual.main(["--total-timesteps", "500", "--run-dir", str(run_copy)] + SMALL)
    assert (run_copy / "args.json").read_bytes() == before
    ppo_residual.main(["--total-timesteps", "500", "--run-dir", str(run_copy), "--overwrite"]
                      + SMALL)
    new = _state(run_copy)["num_timesteps"]
    assert new < 2500  # a new run, not the old one continued
    assert max(r[0] for r in _curve(run_copy)) <= new  # none of the old run's rows
    tb = list((run_copy / "tb").iterdir())  # the new run's only: SB3's folder and our scalars
    assert len([p for p in tb if p.is_dir()]) == 1
    assert len([p for p in tb if p.name.startswith("events.out.tfevents")]) == 1


@pytest.mark.parametrize("option, match", [
    (["--num-envs", "3"], r"--num-envs 3 does not match the run being resumed \(2 in"),
    (["--config", "paper_robust"], r"--config paper_robust\s+is not the scenario"),
    (["--override", "payload.mass=2.5"], r"--override payload.mass=2.5 is not the scenario"),
    (["--learning-rate", "0.5"], r"--learning-rate 0.5 does not match"),
    (["--overwrite"], r"--overwrite cannot be combined with --resume"),
])
def test_resume_refuses_options_that_disagree(run_copy, option, match):
    with pytest.raises(UsageError, match=match):
        ppo_residual.main(["--resume", str(run_copy), "--total-timesteps", "3000"] + option)
    assert _state(run_copy)["resumes"] == 0


def test_resume_accepts_the_run_s_own_options(run_copy):
    ppo_residual.main(["--resume", str(run_copy), "--total-timesteps", "3000", "--config",
                       "hard", "--num-envs", "2", "--no-progress-bar"])
    assert _state(run_copy)["resumes"] == 1


def _damage_args(run):
    args = json.loads((run / "args.json").read_text())
    (run / "args.json").write_text(json.dumps(args | {"num_envs": 1.5}))


@pytest.mark.parametrize("damage, match", [
    (lambda r: (r / "last.zip").unlink(), r"last\.zip not found .*best\.zip is there"),
    (lambda r: (r / "state.json").write_text('{"num_timesteps": 1'),
     r"state\.json is unreadable \(the run state: JSONDecodeError"),
    (lambda r: (r / "vecnormalize.npz").write_bytes(b"\x80\x04garbage"),
     r"vecnormalize\.npz is unreadable \(reward normalisation"),
    (lambda r: (r / "last.zip").write_bytes(b"PK\x03\x04 cut short"),
     r"last\.zip is unreadable .*copy it over last\.zip"),
    (lambda r: (r / "config.yaml").write_text("payload: [1\n"), r"config\.yaml, line 2"),
    (_damage_args, r"args\.json: --num-envs 1\.5 is invalid; allowed: an integer >= 1"),
])
def test_damaged_run_files_are_named(run_copy, damage, match):
    damage(run_copy)
    with pytest.raises((UsageError, ConfigError), match=match) as err:
        ppo_residual.main(["--resume", str(run_copy), "--total-timesteps", "3000"])
    assert "last.zip.zip" not in str(err.value)


# --- options ----------------------------------------------------------------------------------

@pytest.mark.parametrize("option, match", [
    (["--total-timesteps", "0"], r"--total-timesteps 0 is invalid; allowed: an integer >= 1"),
    (["--eval-episodes", "0"], r"--eval-episodes 0 is invalid; allowed: an integer >= 1"),
    (["--num-envs", "0"], r"--num-envs 0 is invalid; allowed: an integer >= 1"),
    (["--eval-steps", "0"], r"--eval-steps 0 is invalid"),
    (["--gamma", "1.5"], r"--gamma 1.5 is invalid; allowed: a number in \(0, 1\]"),
    (["--seed", "-1"], r"--seed -1 is invalid; allowed: an integer >= 0"),
    (["--override", "foo"], r"--override 'foo' is invalid; allowed: key=value"),
    (["--override", "payload.mass=1.0e6"], r"--override payload.mass=1.0e6.*1\.0e\+6"),
    (["--override", "payload.mass=-1"], r"payload\.mass = -1\.0 is invalid; allowed: a finite"),
    (["--config", "nope"], r"config 'nope' not found"),
])
def test_bad_options_are_refused_before_the_run_dir_exists(tmp_path, option, match):
    run = tmp_path / "run"
    with pytest.raises((UsageError, ConfigError), match=match):
        ppo_residual.main(["--run-dir", str(run)] + SMALL + option)
    assert not run.exists()


def test_cli_error_is_one_line(tmp_path):
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "train/ppo_residual.py", "--num-envs", "0",
                          "--run-dir", str(run)], cwd=ROOT, env=ENV, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.splitlines() == ["ppo_residual.py: error: --num-envs 0 is invalid; "
                                       "allowed: an integer >= 1"]
    assert not run.exists()


def test_given_options():
    assert ppo_options.given_options(["--num-envs", "2", "--no-progress-bar", "--override",
                                       "a=1"]) == {"num_envs", "progress_bar", "override"}
    assert ppo_options.given_options([]) == set()


@pytest.mark.parametrize("value", ["1.5", "two"])
def test_a_non_integer_num_envs_is_one_line(value, capsys):
    with pytest.raises(SystemExit) as stop:
        ppo_options.parse_args(["--num-envs", value])
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines() == [
        f"{Path(sys.argv[0]).name}: error: argument --num-envs: invalid int value: '{value}' "
        "(see --help)"]


def test_the_leader_is_the_first_lowest_validation_score(finished_run):
    """``state.json``'s leader is the checkpoint of the lowest score kept in ``scores`` (lower is
    better; the first of equal ones), and ``leader.npz`` is a policy file of it."""
    state = _state(finished_run)
    steps, scores = zip(*state["scores"], strict=True)
    assert len(scores) >= 3 and len(set(scores)) > 1
    first_min = steps[scores.index(min(scores))]
    assert state["leader_step"] == first_min and state["leader_score"] == min(scores)
    assert state["start_step"] == steps[0]
