"""Flying and scoring a suite (``train/evaluation/scoring.py``): policies paired on the same seeds,
the comparison against the better baseline, a crash losing every verdict, and the share of the gap
closed towards the centralised reference."""

import numpy as np
import pytest

from train.common import SUITE_SEED
from train.evaluation import options as eval_options
from train.evaluation.report import format_table
from train.evaluation.scoring import COMPARED, evaluate_suite
from train.evaluation.suite import Cell, Suite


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


def test_compare_against_best_picks_the_lower_mean_baseline():
    """Two baselines with different means per metric: ``best`` is, per metric, the one with
    the lower mean, and the paired difference is taken against it."""
    from train.evaluation.scoring import CellRun, compare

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
        ref = min((n for n in eval_options.REFERENCES if n in pols), key=mean.get)
        g = r["gap_closed"]["learned"][m]
        assert g["baseline"] == "controller" and g["reference"] == ref
        want = (mean["controller"] - mean["learned"]) / (mean["controller"] - mean[ref])
        assert np.isclose(g["share"], want) and 0 < want < 1
