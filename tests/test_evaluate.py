"""train/evaluate.py: its outputs, the models it records, bad input refused before flying in one
clear line (the suite files: ``test_suite.py``; flying and scoring them: ``test_scoring.py``)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cotransport_env.config import ConfigError  # noqa: E402
from cotransport_env.package_data import MODEL_DIR  # noqa: E402
from train import evaluate  # noqa: E402
from train.common import UNRECORDED, model_seeds  # noqa: E402
from train.evaluation import run as eval_run  # noqa: E402

FAST = ["--episodes", "2", "--steps", "20", "--no-plots", "--no-progress-bar"]


def test_seen_seeds_come_from_the_record_kept_with_each_model(tmp_path):
    """cotransport_env/data/models/residual_args.json (run seed 0) gives its training block and the
    validation range; a model without a record counts as having seen everything from 900 000 on; the
    tuned gains were tuned in run seed 0's block; the plain controller has seen nothing."""
    models = {"residual": str(MODEL_DIR / "residual.zip"),
              "s1": str(MODEL_DIR / "residual_seeds" / "residual_s1.zip")}
    seen = eval_run.seen_seeds(["controller", "integral_tuned", "residual", "s1"], models)
    assert seen["residual"] == {"training": range(1_000_000, 1_100_000),
                                "validation": range(900_000, 1_000_000)}
    assert seen["s1"] == {"any": UNRECORDED} and UNRECORDED.start == 900_000
    assert seen["integral_tuned"] == {"tuning": range(1_000_000, 1_100_000)}
    assert "controller" not in seen
    run = tmp_path / "run"
    run.mkdir()
    (run / "args.json").write_text(json.dumps({"seed": 3}))
    assert model_seeds(run / "best.zip")["training"] == range(1_300_000, 1_400_000)
    (run / "args.json").write_text(json.dumps({"seed": -2}))
    with pytest.raises(ValueError, match="args.json: training record: seed = -2"):
        model_seeds(run / "best.zip")


def test_cli_writes_narrow_table_and_portable_results(tmp_path):
    out = tmp_path / "ev"
    res = evaluate.main(["--scenario", "paper_robust", "--policy", "controller", "--policy",
                         "integral", "--out", str(out)] + FAST)
    assert set(res["paper_robust"]["summary"]) == {"controller", "integral"}
    table = (out / "table.txt").read_text()
    assert max(len(line) for line in table.splitlines()) < 120 and "rms_pos mm" in table
    for name in ("results.csv", "comparisons.csv", "results.json"):
        assert (out / name).exists()
    data = json.loads((out / "results.json").read_text())  # strict JSON (no Infinity)
    assert data["args"]["episodes"] == 2 and "residual" not in data["models"]
    assert data["args"]["out"] == "ev"  # outside the repository: the name only


def test_an_earlier_evaluation_is_replaced_only_with_overwrite(tmp_path):
    """A second run into the same ``--out`` once exited 0 and replaced ``results.json``."""
    out = tmp_path / "ev"
    argv = ["--scenario", "paper_robust", "--policy", "controller", "--out", str(out)] + FAST
    evaluate.main(argv)
    before = (out / "results.json").read_bytes()
    (out / "results.json").write_bytes(before.replace(b'"jobs"', b'"jobs_marked"'))
    with pytest.raises(ValueError, match=rf"--out {out} holds the results of an earlier "
                                         rf"evaluation \({out / 'comparisons.csv'}, .*"
                                         rf"--overwrite to replace them"):
        evaluate.main(argv)
    assert b'"jobs_marked"' in (out / "results.json").read_bytes()
    evaluate.main(argv + ["--overwrite"])
    again, first = (json.loads(t)["results"]["paper_robust"]
                    for t in ((out / "results.json").read_text(), before))
    assert again["episodes"] == first["episodes"] and again["summary"] == first["summary"]
    assert b'"jobs_marked"' not in (out / "results.json").read_bytes()


def test_an_output_folder_that_cannot_be_written_is_one_line(tmp_path, capsys):
    (tmp_path / "a_file").write_text("")
    out = tmp_path / "a_file" / "ev"
    assert evaluate.cli(["--scenario", "paper_robust", "--policy", "controller", "--out",
                         str(out)] + FAST) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"evaluate.py: error: could not write {out}: Not a directory (nothing was replaced; "
        f"the previous file, if any, is unchanged)"]


def test_model_recorded_relative_to_the_repository(tmp_path):
    rec = eval_run.file_record(MODEL_DIR / "residual_hard.zip")
    assert rec["path"] == "models/residual_hard.zip" and len(rec["sha256"]) == 64
    outside = tmp_path / "m.zip"
    outside.write_bytes(b"x")
    assert eval_run.file_record(outside)["path"] == "m.zip"


@pytest.mark.parametrize("argv, message", [
    (["--scenario", "paper_robust", "--scenario", "nope"], "config 'nope' not found"),
    (["--suite", "nope"], "suite 'nope' not found"),
    (["--episodes", "0"], "episodes = 0"),
    (["--steps", "0"], "--steps 0"),
    (["--policy", "bogus"], "unknown policy"),
    (["--model", "nope.zip"], "model 'nope.zip': no such file"),
    (["--extra-model", "noequals"], "NAME=PATH"),
    (["--extra-model", "a=models/residual_stress.npz", "--extra-model", "a=models/residual.npz",
      "--scenario", "paper_robust", "--policy", "controller", "--episodes", "1", "--steps", "1"],
     r"'a=models/residual.npz': the name 'a' is given twice \(also a=models/residual_stress"),
])
def test_bad_input_is_rejected_before_flying(tmp_path, argv, message):
    with pytest.raises((ValueError, ConfigError, FileNotFoundError), match=message):
        evaluate.main(argv + ["--out", str(tmp_path / "o"), "--no-progress-bar"])
    assert not (tmp_path / "o").exists()  # nothing flown, nothing written


def test_model_of_another_task_is_named(tmp_path):
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3 import PPO

    env = gym.make("Pendulum-v1")  # a PPO zip whose observations are not the residual features
    path = tmp_path / "pendulum.zip"
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, device="cpu").save(path)
    with pytest.raises(ValueError, match=r"takes observations \(3,\).*another task"):
        evaluate.main(["--model", str(path), "--out", str(tmp_path / "o")] + FAST)
    (tmp_path / "corrupt.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt.zip.*not a zip archive"):
        evaluate.main(["--model", str(tmp_path / "corrupt.zip"), "--out", str(tmp_path / "o")]
                      + FAST)


def test_cli_exits_with_one_clear_line():
    r = subprocess.run([sys.executable, "train/evaluate.py", "--suite", "paper", "--model",
                        "nope.zip"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "evaluate.py: error: model 'nope.zip': no such file; allowed: a residual policy .npz "
        "or an SB3 PPO .zip"]


def test_random_courses_are_seeded_smooth_and_bounded():
    from cotransport_env.trajectory import ORIGIN, random_course
    from cotransport_env.trajectory.references import RANDOM_MAX_ACC, RANDOM_MAX_SPEED

    peaks = []
    for seed in range(8):
        tr = random_course(seed, 20.0)
        t = np.linspace(0.0, tr.duration, 40001)
        v = np.linalg.norm(tr.evaluate(t, 1), axis=-1).max()
        a = np.linalg.norm(tr.evaluate(t, 2), axis=-1).max()
        assert v <= RANDOM_MAX_SPEED and a <= RANDOM_MAX_ACC
        peaks.append(max(v / RANDOM_MAX_SPEED, a / RANDOM_MAX_ACC))
        np.testing.assert_allclose(tr.evaluate(0.0), ORIGIN, atol=1e-12)
        for k in range(1, 5):  # at rest at both ends
            np.testing.assert_allclose(tr.evaluate(np.array([0.0, tr.duration]), k), 0,
                                       atol=1e-9)
        assert tr.duration >= 20.0 - 1e-9
    assert min(peaks) > 0.99  # retimed up to a limit, not arbitrarily slow
    np.testing.assert_array_equal(random_course(3, 20.0).coefficients,
                                  random_course(3, 20.0).coefficients)
    assert not np.allclose(random_course(3, 20.0).evaluate(4.0),
                           random_course(4, 20.0).evaluate(4.0))
    with pytest.raises(ValueError, match="reference.seed"):
        random_course(-1, 20.0)


def test_committed_results_name_no_machine_paths():
    for path in MODEL_DIR.rglob("*.json"):
        text = path.read_text()
        assert '"/' not in text and ":\\\\" not in text, f"{path} records an absolute path"


def test_gif_is_written_and_announced(tmp_path, capsys):
    from baselines import DistributedWrenchController, IntegralWrenchController
    from cotransport_env.config import load_config

    pols = {"controller": DistributedWrenchController.from_config,
            "integral": IntegralWrenchController.from_config}
    path = tmp_path / "hard.gif"
    n = eval_run.hard_gif(load_config("hard"), pols, 0, path, every=10, steps=25)
    assert n == 3 and path.stat().st_size > 0  # frames at steps 0, 10, 20
    out = capsys.readouterr().out
    assert "rendering controller" in out and f"wrote {path} (3 frames)" in out


def test_cli_flies_the_centralised_rows_and_tables_the_gap(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "ev"
    res = evaluate.main(["--scenario", "paper_robust", "--policy", "controller", "--policy",
                         "centralised", "--policy", "centralised_pd", "--extra-model",
                         f"learned={MODEL_DIR / 'residual_hard.zip'}", "--out",
                         str(out)] + FAST)
    assert set(res["paper_robust"]["summary"]) == {"controller", "centralised",
                                                   "centralised_pd", "learned"}
    assert set(res["paper_robust"]["gap_closed"]) == {"learned"}
    table = (out / "table.txt").read_text()
    assert "learned gap closed" in table and max(len(x) for x in table.splitlines()) < 120
    rows = (out / "gap_closed.csv").read_text().splitlines()
    assert rows[0].startswith("cell,policy,metric,share") and len(rows) == 3


def test_plots_are_named_by_the_scenario_inside_out(tmp_path, monkeypatch):
    """``--scenario ../../x.yaml`` wrote its plot outside ``--out``, and an absolute scenario
    path made nested ``errors_<absolute path>`` folders."""
    (tmp_path / "x.yaml").write_text("base: paper_robust\n")
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    evaluate.main(["--scenario", "../../x.yaml", "--scenario", str(tmp_path / "x.yaml"),
                   "--policy", "controller", "--episodes", "1", "--steps", "5",
                   "--no-progress-bar", "--out", "out"])
    plots = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.png"))
    assert plots == [Path("a/b/out/errors_x.png"), Path("a/b/out/errors_x_2.png")]
    assert not [p for p in (work / "out").iterdir() if p.is_dir()]
