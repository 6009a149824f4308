"""The evaluation suites and train/evaluate.py: checks before flying, outputs, clear errors."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cotransport_env.config import ConfigError  # noqa: E402
from cotransport_env.sim.simulator import TransportSim  # noqa: E402
from train import eval_options, eval_run, evaluate  # noqa: E402
from train.common import SUITE_SEED, UNRECORDED, model_seeds  # noqa: E402
from train.report import format_table  # noqa: E402
from train.scoring import COMPARED, evaluate_suite  # noqa: E402
from train.suite import (  # noqa: E402
    Cell,
    SeenSeedWarning,
    Suite,
    check_seeds,
    hover_fraction,
    load_suite,
    suite_names,
)

FAST = ["--episodes", "2", "--steps", "20", "--no-plots", "--no-progress-bar"]


def test_shipped_suites_load_and_every_cell_is_flyable():
    assert {"paper", "generalisation"} <= set(suite_names())
    gen = {c.name: c for c in load_suite("generalisation").cells}
    assert np.isclose(hover_fraction(gen["n6"].config()), 2.0 * 9.8 / (24 * 0.9))  # 91 %
    sizes = {gen[k].config().attachments.num_quadrotors for k in ("n6", "n12", "n16")}
    assert sizes == {6, 12, 16}
    refs = {gen[k].config().reference.name for k in ("circle", "waypoints", "random")}
    assert refs == {"circle", "fig5", "random"}
    for cell in gen.values():  # each keeps paper_robust's noise, perturbation, initial error
        cfg = cell.config()
        assert cfg.noise.position == 0.02 and cfg.attachments.perturbation_radius == 0.05
        assert cfg.initial.position_error == 0.1 and hover_fraction(cfg) < 0.92


def test_random_cell_flies_one_course_per_group():
    cell = {c.name: c for c in load_suite("generalisation").cells}["random"]
    groups = cell.groups(list(range(SUITE_SEED, SUITE_SEED + 50)))
    assert len(groups) == 10 and all(len(s) == 5 for _, s in groups)
    assert [cfg.reference.seed for cfg, s in groups] == [s[0] for _, s in groups]
    a, b = (TransportSim(cfg, 1).reference.sample(np.array([5.0])).position for cfg, _ in
            groups[:2])
    assert not np.allclose(a, b)
    with pytest.raises(ValueError, match="equal groups"):
        cell.groups([1, 2, 3])


def test_unflyable_and_bad_cells_fail_before_flying(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("cells:\n  n4: {base: paper_robust, overrides: {num_quadrotors: 4}}\n")
    with pytest.raises(ConfigError, match="suite cell 'n4'.*f_max"):  # cannot hover
        load_suite(bad)
    bad.write_text("cells:\n  n6: {base: paper_robust, overrides: {num_quadrotors: 6, "
                   "payload.mass: 2.1}}\n")
    with pytest.raises(ConfigError, match="n6.*95% of f_max.*below 95%"):  # hovers, no margin
        load_suite(bad)
    bad.write_text("cells:\n  x: {base: paper_robust, overrides: {payload.mas: 2}}\n")
    with pytest.raises(ConfigError, match="suite cell 'x'.*payload.mas"):
        load_suite(bad)
    bad.write_text("cells:\n  x: {base: paper_robust}\nepisodez: 3\n")
    with pytest.raises(ConfigError, match="episodez"):
        load_suite(bad)
    with pytest.raises(ConfigError, match="known"):
        load_suite("nope")


ONE_CELL = "cells:\n  a: {base: paper_8quad}\n"


@pytest.mark.parametrize("text, match", [  # issue 19, item 6
    ("cells:\n  a: {base: paper_8quad}\n  a: {base: paper_robust}\n", r"duplicate key 'a'"),
    ("steady_fraction: 2.0\n" + ONE_CELL, r"steady_fraction = 2\.0 .*allowed: .*\(0, 1\]"),
    ("steady_fraction: 0\n" + ONE_CELL, r"steady_fraction = 0.*\(0, 1\]"),
    ("steady_fraction: .nan\n" + ONE_CELL, r"steady_fraction = nan.*finite"),
    ("settle_threshold: -1\n" + ONE_CELL, r"settle_threshold = -1.*> 0"),
    ("settle_threshold: .inf\n" + ONE_CELL, r"settle_threshold = inf.*finite"),
    ("episodes: 0\n" + ONE_CELL, r"episodes = 0 .*allowed: an integer in \[1, 800000\]"),
    ("episodes: 2.7\n" + ONE_CELL, r"episodes = 2\.7 .*an integer"),
    ("episodes: true\n" + ONE_CELL, r"episodes = True .*an integer"),
    ("name: [1, 2]\n" + ONE_CELL, r"name = \[1, 2\] .*a non-empty string"),
    ("description: 5\n" + ONE_CELL, r"description = 5 .*a string"),
    ("episodes: 7\ncells:\n  r: {base: paper_8quad, references: 2}\n",
     r"episodes = 7 .*multiple of .*'r'.* 2"),
    ("cells:\n  a: {base: paper_8quad, references: 2.0}\n", r"'a': references = 2\.0"),
    ("cells:\n  a: {base: [paper_8quad]}\n", r"'a': base = \['paper_8quad'\]"),
    ("cells:\n  a: {base: paper_8quad, overrides: [1]}\n", r"'a': overrides = \[1\]"),
    ("cells:\n  a: {base: paper_8quad, overrides: {1: 2}}\n", r"'a': overrides key 1"),
    ("cells:\n  a: {base: paper_8quad, colour: red}\n", r"'a': unknown key.*'colour'"),
    ("cells:\n  7: {base: paper_8quad}\n", r"cell name = 7 .*a non-empty string"),
    ("cells:\n  a: {base: paper_8quad}\nepisodes: 1.0e3\n", r"line 3.*1\.0e\+3"),
])
def test_every_suite_field_is_checked_with_its_range_before_anything_flies(
        tmp_path, monkeypatch, text, match):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    monkeypatch.setattr("train.scoring.run_episodes", lambda *a, **k: pytest.fail("flown"))
    with pytest.raises(ConfigError, match=match) as err:
        evaluate_suite(path, {"c": lambda cfg: None}, progress=False)
    assert str(err.value).startswith(f"suite file {path}") and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=match):
        load_suite(path)


def test_suites_built_in_code_are_checked_as_the_files_are():
    cell = Cell("a", "paper_8quad")
    with pytest.raises(ConfigError, match=r"steady_fraction = 2\.0"):
        Suite("s", (cell,), steady_fraction=2.0)
    with pytest.raises(ConfigError, match=r"cell names \(\['a'\] given twice\)"):
        Suite("s", (cell, Cell("a", "paper_robust")))
    with pytest.raises(ConfigError, match=r"suite cell 'a': references = 0"):
        Cell("a", "paper_8quad", references=0)
    s = Suite("s", [cell], episodes=np.int64(4), steady_fraction=1)
    assert s.cells == (cell,) and type(s.episodes) is int and type(s.steady_fraction) is float


def test_evaluate_suite_pairs_policies_on_the_same_seeds():
    from baselines import DistributedWrenchController, IntegralWrenchController

    suite = Suite("t", (Cell("robust", "paper_robust"),))
    pols = {"controller": DistributedWrenchController.from_config,
            "integral": IntegralWrenchController.from_config}
    res, runs = evaluate_suite(suite, pols, episodes=3, steps=60, baselines=("controller",),
                               progress=False)
    r = res["robust"]
    assert r["seeds"] == [SUITE_SEED, SUITE_SEED + 2]
    d = np.subtract(r["episodes"]["integral"]["rms_pos"], r["episodes"]["controller"]["rms_pos"])
    c = r["compare"]["integral - controller"]["rms_pos"]
    assert np.isclose(c["mean"], d.mean()) and c["n"] == 3
    assert r["compare"]["integral - best"]["rms_pos"]["baseline"] == "controller"
    for k in ("rms_pos", "ss_rms_pos", "success", "fallbacks", "settle_time"):
        assert k in r["summary"]["integral"]
    with pytest.raises(ValueError, match="seed = -1; allowed: an integer >= 0"):
        evaluate_suite(suite, pols, episodes=3, seed0=-1, progress=False)


def test_any_seed_is_allowed_and_seen_seeds_are_warned_about():
    seen = {"residual": {"training": range(1_000_000, 1_100_000),
                         "validation": range(900_000, 1_000_000)}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning on fresh seeds, however large
        assert check_seeds(5_000_000, 3, seen) == [5_000_000, 5_000_001, 5_000_002]
        assert check_seeds(899_997, 3, seen)[-1] == 899_999  # the last one below validation
    with pytest.warns(SeenSeedWarning, match=r"seeds 900000 \.\. 900001 are among the "
                      r"validation seeds of 'residual' \(900000 \.\. 999999\)"):
        check_seeds(899_999, 3, seen)
    with pytest.warns(SeenSeedWarning, match="1099999 are among the training seeds"):
        check_seeds(1_099_999, 2, seen)
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="allowed: an integer >= 0"):
            check_seeds(bad, 3)


def test_check_seeds_boundaries():
    """Seed 0 and a single episode are allowed; suite seeds that end just where a seen range
    begins, or begin just where it ends, overlap nothing."""
    seen = {"residual": {"training": range(10, 20)}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_seeds(0, 1) == [0]
        assert check_seeds(0, 10, seen) == list(range(10))
        assert check_seeds(20, 1, seen) == [20]
    with pytest.warns(SeenSeedWarning, match=r"seeds 19 \.\. 19 are among the training"):
        check_seeds(19, 1, seen)
    with pytest.warns(SeenSeedWarning, match=r"seeds 10 \.\. 10 are among the training"):
        check_seeds(0, 11, seen)
    with pytest.raises(ValueError, match="episodes = 0; allowed: an integer >= 1"):
        check_seeds(0, 0)


def test_compare_against_best_picks_the_lower_mean_baseline():
    """Two baselines with different means per metric: ``best`` is, per metric, the one with
    the lower mean, and the paired difference is taken against it."""
    from train.scoring import CellRun, compare

    def run(**values):
        t = np.zeros(2)
        return CellRun({k: np.asarray(v, float) for k, v in values.items()}, t,
                       np.zeros((3, 2)), np.zeros((3, 2)), 0.0)

    runs = {"a": run(rms_pos=[1.0, 1.1, 1.2], ss_rms_pos=[5.0, 5.0, 5.0], max_pos=[2, 2, 2]),
            "b": run(rms_pos=[3.0, 3.0, 3.0], ss_rms_pos=[0.5, 0.6, 0.7], max_pos=[9, 9, 9]),
            "p": run(rms_pos=[2.0, 2.0, 2.0], ss_rms_pos=[1.0, 1.0, 1.0], max_pos=[4, 4, 4])}
    out = compare(runs, ("a", "b"))
    best = out["p - best"]
    assert {m: best[m]["baseline"] for m in COMPARED} == \
        {"rms_pos": "a", "ss_rms_pos": "b", "max_pos": "a"}
    assert np.isclose(best["rms_pos"]["mean"], 2.0 - 1.1)
    assert np.isclose(best["ss_rms_pos"]["mean"], 1.0 - 0.6)
    assert np.isclose(best["max_pos"]["mean"], 2.0)
    assert "a - best" not in out and "b - best" not in out


def test_seen_seeds_come_from_the_record_kept_with_each_model(tmp_path):
    """models/residual_args.json (run seed 0) gives its training block and the validation
    range; a model without a record counts as having seen everything from 900 000 on; the
    tuned gains were tuned in run seed 0's block; the plain controller has seen nothing."""
    models = {"residual": str(ROOT / "models" / "residual.zip"),
              "s1": str(ROOT / "models" / "residual_seeds" / "residual_s1.zip")}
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


def test_a_policy_that_crashes_at_once_loses_every_verdict():
    """All rotors off from the first step: the payload falls out of the 1 m tube within the
    1 s horizon.  Through the suite's compare path every episode is a pair, the crash loses
    both metrics against every baseline, and the verdict is a loss on success first."""
    from baselines import DistributedWrenchController, IntegralWrenchController
    from train import readme_table as rt
    from train.tune_integral import load_gains

    class Off:
        def thrusts_and_fallback(self, obs):
            return np.zeros(obs.shape[:-1] + (4,)), np.zeros(obs.shape[:-1], bool)

    gains = load_gains()
    pols = {"controller": DistributedWrenchController.from_config,
            "integral_tuned": lambda cfg: IntegralWrenchController.from_config(cfg, gains),
            "off": lambda cfg: Off()}
    res, runs = evaluate_suite(Suite("t", (Cell("robust", "paper_robust"),)), pols, episodes=4,
                               steps=100, baselines=("controller", "integral_tuned"),
                               progress=False)
    r = res["robust"]
    assert r["summary"]["off"]["success"]["mean"] == 0.0
    assert r["summary"]["controller"]["success"]["mean"] == 1.0
    assert np.all(runs["robust"]["off"].values["ss_rms_pos"] > 0.5)  # crashed before 0.5 s
    for pair in ("off - controller", "off - integral_tuned", "off - best"):
        for m in COMPARED:
            c = r["compare"][pair][m]
            assert c["n"] == 4 and c["lo"] > 0, (pair, m, c)
    assert rt.verdict("robust", rt.against_best(r, "off")) == "loss (success)"
    assert rt.verdict("robust", rt.against_all(r, "off")) == "loss (success)"
    assert "0 [0, 49]" in format_table(res, ("controller", "integral_tuned"))  # Wilson, 0 of 4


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


def test_model_recorded_relative_to_the_repository(tmp_path):
    rec = eval_run.file_record(ROOT / "models" / "residual_hard.zip")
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
    for path in (ROOT / "models").rglob("*.json"):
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


def test_gap_closed_between_the_best_baseline_and_the_centralised_reference():
    from baselines import CentralisedReference, DistributedWrenchController
    from baselines import IntegralWrenchController as Learned  # stands in for a learned policy

    suite = Suite("t", (Cell("robust", "paper_robust"),))
    pols = {"controller": DistributedWrenchController.from_config, "learned": Learned.from_config,
            "centralised": CentralisedReference.from_config,
            "centralised_pd": lambda cfg: CentralisedReference.from_config(cfg, integral=False)}
    res, _ = evaluate_suite(suite, pols, episodes=2, steps=300, baselines=("controller",),
                            references=eval_options.REFERENCES, progress=False)
    r = res["robust"]
    assert set(r["gap_closed"]) == {"learned"}
    for m in ("rms_pos", "ss_rms_pos"):
        mean = {p: np.mean(r["episodes"][p][m]) for p in pols}
        ref = min(eval_options.REFERENCES, key=mean.get)
        g = r["gap_closed"]["learned"][m]
        assert g["baseline"] == "controller" and g["reference"] == ref
        want = (mean["controller"] - mean["learned"]) / (mean["controller"] - mean[ref])
        assert np.isclose(g["share"], want) and 0 < want < 1


def test_cli_flies_the_centralised_rows_and_tables_the_gap(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "ev"
    res = evaluate.main(["--scenario", "paper_robust", "--policy", "controller", "--policy",
                         "centralised", "--policy", "centralised_pd", "--extra-model",
                         f"learned={ROOT / 'models' / 'residual_hard.zip'}", "--out",
                         str(out)] + FAST)
    assert set(res["paper_robust"]["summary"]) == {"controller", "centralised",
                                                   "centralised_pd", "learned"}
    assert set(res["paper_robust"]["gap_closed"]) == {"learned"}
    table = (out / "table.txt").read_text()
    assert "learned gap closed" in table and max(len(x) for x in table.splitlines()) < 120
    rows = (out / "gap_closed.csv").read_text().splitlines()
    assert rows[0].startswith("cell,policy,metric,share") and len(rows) == 3
