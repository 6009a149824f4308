"""train/readme_table.py: the verdicts by hand, and the README's table is the suite run's."""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cotransport_env.package_data import MODEL_DIR  # noqa: E402
from train import readme_table as rt  # noqa: E402


def _d(mean, lo, hi, rel=0.0, base="integral_tuned", success=0.0, det=None):
    return {"mean": mean, "lo": lo, "hi": hi, "relative": rel, "baseline": base,
            "success_difference": success, "deterministic": lo == hi if det is None else det}


@pytest.mark.parametrize("whole, ss, want", [
    (_d(-2e-3, -3e-3, -1e-3), _d(-1e-4, -2e-4, -1e-5), "win"),
    (_d(-2e-3, -3e-3, -1e-3), _d(1e-4, -2e-4, 3e-4), "not apart"),
    (_d(-2e-3, -3e-3, -1e-3), _d(1e-3, 5e-4, 2e-3), "loss"),
    (_d(1e-5, 1e-5, 1e-5, 0.04), _d(-1e-5, -1e-5, -1e-5, -0.1), "win (within +5 %)"),
    (_d(1e-5, 1e-5, 1e-5, 0.06), _d(-1e-5, -1e-5, -1e-5, -0.1), "loss (over +5 %)"),
    # a lower success rate loses whatever the errors (issue 18); a higher one still wins
    (_d(-2e-3, -3e-3, -1e-3, success=-0.02), _d(-1e-4, -2e-4, -1e-5, success=-0.02),
     "loss (success)"),
    (_d(1e-5, 1e-5, 1e-5, 0.04), _d(-1e-5, -1e-5, -1e-5, -0.1, success=-0.02),
     "loss (success)"),
    (_d(-2e-3, -3e-3, -1e-3, success=0.02), _d(-1e-4, -2e-4, -1e-5, success=0.02), "win"),
])
def test_verdicts(whole, ss, want):
    assert rt.verdict("cell", {"rms_pos": whole, "ss_rms_pos": ss}) == want


def test_bit_identical_rows_of_a_noisy_cell_are_not_apart():
    """Two rows that flew alike differ by exactly 0 in every episode: a zero-width interval
    at 0, which is no win (issue 29 item 5); their own intervals show the cell is noisy."""
    row = {m: {"mean": 0.02, "lo": 0.018, "hi": 0.022} for m in rt.METRICS}
    row["success"] = {"mean": 1.0, "lo": 0.93, "hi": 1.0}
    zero = {"mean": 0.0, "lo": 0.0, "hi": 0.0, "relative": 0.0}
    res = {"summary": {"controller": row | {m: {"mean": 0.05, "lo": 0.04, "hi": 0.06}
                                            for m in rt.METRICS},
                       "integral_tuned": row, "residual": row},
           "compare": {f"residual - {b}": {m: zero for m in rt.METRICS}
                       for b in ("integral_tuned", "controller")}}
    assert rt.verdict("cell", rt.against_best(res, "residual")) == "not apart"
    fixed = {m: {"mean": 0.02, "lo": 0.02, "hi": 0.02} for m in rt.METRICS}
    for n in ("integral_tuned", "residual"):  # no randomness at all: the +5 % rule
        res["summary"][n] = res["summary"][n] | fixed
    assert rt.verdict("cell", rt.against_best(res, "residual")) == "win (within +5 %)"
    # 50 equal values: a standard deviation of 1e-20, bounds a last digit apart (the suite
    # run's paper_8quad) are still no randomness
    res["summary"]["integral_tuned"]["rms_pos"] = {"mean": 0.02, "lo": 0.019999999999999997,
                                                   "hi": 0.020000000000000004}
    assert rt.verdict("cell", rt.against_best(res, "residual")) == "win (within +5 %)"
    # an SB3 student's float32 network: its equal episodes spread by 1.6e-7 of the mean
    # (the shipped residual_teacher.npz in paper_8quad); a spread of 1e-4 is randomness
    for spread, want in ((1.6e-7, "win (within +5 %)"), (1e-4, "not apart")):
        res["summary"]["residual"]["rms_pos"] = {"mean": 0.02, "lo": 0.02 * (1 - spread / 2),
                                                 "hi": 0.02 * (1 + spread / 2)}
        assert rt.verdict("cell", rt.against_best(res, "residual")) == want


def test_table_row_by_hand():
    """Per metric the better of controller and tuned integral by mean; the footnote counts
    the cells won against every baseline run (``- best``, here also the default integral)."""
    def s(w, ss, ok=1.0, lo=0.93):
        return {"rms_pos": {"mean": w}, "ss_rms_pos": {"mean": ss},
                "success": {"mean": ok, "lo": lo, "hi": 1.0}}

    vs_tuned = {"rms_pos": _d(-0.005, -0.006, -0.004, -0.2),
                "ss_rms_pos": _d(-0.001, -0.0015, -0.0005, -0.25)}
    vs_ctrl = {"rms_pos": _d(-0.04, -0.05, -0.03, -0.6), "ss_rms_pos": _d(-0.047, -0.05, -0.04,
                                                                          -0.9)}
    results = {"c": {"summary": {"controller": s(0.06, 0.05), "integral_tuned": s(0.025, 0.004),
                                 "residual": s(0.02, 0.003)},
                     "compare": {"residual - integral_tuned": vs_tuned,
                                 "residual - controller": vs_ctrl,
                                 "residual - best": {"rms_pos": vs_tuned["rms_pos"],
                                                     "ss_rms_pos": _d(1e-4, -1e-4, 3e-4)}}}}
    lines = rt.table(results).splitlines()
    assert lines[2] == ("| c | 60 / 50 | 25 / 4 | 20 / 3 | -5 [-6, -4] (-20 %, vs integral_tuned)"
                        " | -1 [-1.5, -0.5] (-25 %, vs integral_tuned) | 100 [93, 100] | win | "
                        "n/a | n/a |")
    assert lines[-1].endswith("wins in 0 of 1 cells.")
    gap = {m: {"reference_mean": r, "share": sh, "baseline": "integral_tuned",
               "baseline_mean": b, "reference": "centralised"}
           for m, r, b, sh in (("rms_pos", 0.015, 0.025, 0.5), ("ss_rms_pos", 0.001, 0.004,
                                                                 None))}
    results["c"]["gap_closed"] = {"residual": gap}
    below = {m: _d(-0.01, -0.011, -0.009) for m in rt.METRICS}
    results["c"]["compare"]["centralised - integral_tuned"] = below
    assert rt.table(results).splitlines()[2].endswith("| win | 15 / 1 | 50 % / n/a |")
    # a limit 4 % below the baseline (issue 29: the observer's centralised row in hard is
    # 0.3 % below it): no gap to close, not a share of thousands of percent
    gap["rms_pos"] |= {"reference_mean": 0.024, "share": -166.0}
    assert rt.table(results).splitlines()[2].endswith("| win | 24 / 1 | no gap / n/a |")
    gap["rms_pos"] |= {"reference_mean": 0.015, "share": 0.5}  # material, but not apart:
    results["c"]["compare"]["centralised - integral_tuned"]["rms_pos"] = _d(-0.01, -0.02, 0.001)
    assert rt.table(results).splitlines()[2].endswith("| win | 15 / 1 | no gap / n/a |")
    results["c"]["compare"]["centralised - integral_tuned"] = below
    results["c"]["summary"]["controller"] = s(0.06, 0.002)  # now the better in steady state
    assert "-47 [-50, -40] (-90 %, vs controller) | 100 [93, 100] | win" in rt.table(results)
    # one episode of 50 lost: 98 [89, 100] %, below the baselines' 100 %: a loss
    results["c"]["summary"]["residual"]["success"] = {"mean": 0.98, "lo": 0.894, "hi": 0.996}
    assert "| 98 [89, 100] | loss (success) |" in rt.table(results)


def test_readme_and_results_page_show_the_committed_suite_run(tmp_path):
    """docs/results.md's table and the README's short one are exactly what readme_table.py
    makes of the shipped results.json, and --update writes each between its markers."""
    run = json.loads((MODEL_DIR / "residual_eval" / "results.json").read_text())
    from train.evaluation.options import DEFAULT_MODEL
    from train.evaluation.run import portable

    assert rt.SHIPPED == "models/residual_teacher.npz" == portable(DEFAULT_MODEL)
    policy = rt.shipped_policy(run)
    full, short = rt.table(run["results"], policy), rt.summary(run, policy)
    assert rt.readme_table(ROOT / "docs" / "results.md") == full
    assert rt.readme_table(ROOT / "README.md", rt.SUMMARY) == short
    readme, page = tmp_path / "README.md", tmp_path / "results.md"
    readme.write_text(f"x\n{rt.SUMMARY[0]}\nold\n{rt.SUMMARY[1]}\ny\n")
    page.write_text(f"a\n{rt.START}\nold\n{rt.END}\nb\n")
    rt.main([str(MODEL_DIR / "residual_eval" / "results.json"), "--update", str(readme),
             str(page)])
    assert rt.readme_table(readme, rt.SUMMARY) == short and readme.read_text().startswith("x\n")
    assert rt.readme_table(page) == full and page.read_text().endswith(f"{rt.END}\nb\n")
    plain = tmp_path / "plain.md"
    plain.write_text("no tables\n")
    with pytest.raises(ValueError, match="plain.md: none of the markers"):
        rt.update_files([plain], {rt.TABLE: full, rt.SUMMARY: short})


def test_summary_by_hand():
    """The paper suite's rows, and the cells won counted per suite."""
    def s(w, ss):
        return {"rms_pos": {"mean": w}, "ss_rms_pos": {"mean": ss},
                "success": {"mean": 1.0, "lo": 0.93, "hi": 1.0}}

    win = {"rms_pos": _d(-1e-3, -2e-3, -5e-4), "ss_rms_pos": _d(-1e-4, -2e-4, -5e-5)}
    lose = {"rms_pos": _d(1e-3, 5e-4, 2e-3), "ss_rms_pos": _d(-1e-4, -2e-4, -5e-5)}

    def cell(compare):
        return {"summary": {"controller": s(0.06, 0.05), "integral_tuned": s(0.025, 0.004),
                            "residual": s(0.02, 0.003)},
                "compare": {"residual - integral_tuned": compare,
                            "residual - controller": win}}

    run = {"suites": {"paper": {"cells": ["a"]}, "other": {"cells": ["b", "c"]}},
           "results": {"a": cell(win), "b": cell(win), "c": cell(lose)}}
    lines = rt.summary(run).splitlines()
    assert lines[2] == "| a | 60 / 50 | 25 / 4 | 20 / 3 | 100 [93, 100] | win |"
    assert len(lines) == 5 and "Wins in 2 of 3 cells" in lines[-1]
    assert "(paper 1 of 1, other 1 of 2)" in lines[-1]


def test_seeds_table_by_hand():
    def s(w, ss):
        return {"rms_pos": {"mean": w}, "ss_rms_pos": {"mean": ss}, "success": {"mean": 1.0}}

    win = {"rms_pos": _d(-1e-3, -2e-3, -5e-4), "ss_rms_pos": _d(-1e-4, -2e-4, -5e-5)}
    lose = {"rms_pos": _d(-1e-3, -2e-3, -5e-4), "ss_rms_pos": _d(1e-4, -2e-4, 3e-4)}
    results = {"c": {"summary": {"controller": s(0.06, 0.05), "integral_tuned": s(0.025, 0.004),
                                 "a": s(0.02, 0.003), "b": s(0.022, 0.005)},
                     "compare": {"a - integral_tuned": win, "b - integral_tuned": lose,
                                 "a - controller": win, "b - controller": win}}}
    lines = rt.seeds_table(results, ["a", "b"]).splitlines()
    assert lines[2] == "| c | whole | 25 (integral_tuned) | 20 | 22 | 21 (20-22) | 2/2 |"
    assert lines[3] == "| c | steady | 4 (integral_tuned) | 3 | 5 | 4 (3-5) | 1/2 |"


def test_the_observer_is_a_baseline_and_a_column_when_flown():
    """With the observer flown, the best column and the verdict are against the better of
    controller, tuned integral and observer (issue 29 item 2), and the table shows it."""
    def s(w, ss):
        return {"rms_pos": {"mean": w, "lo": w - 1e-3, "hi": w + 1e-3},
                "ss_rms_pos": {"mean": ss, "lo": ss - 1e-4, "hi": ss + 1e-4},
                "success": {"mean": 1.0, "lo": 0.93, "hi": 1.0}}

    worse = {"rms_pos": _d(0.002, 0.001, 0.003, 0.1, "observer"),
             "ss_rms_pos": _d(0.0005, 0.0001, 0.0009, 0.2, "observer")}
    better = {m: _d(-0.005, -0.006, -0.004, -0.2) for m in rt.METRICS}
    results = {"c": {"summary": {"controller": s(0.06, 0.05), "integral_tuned": s(0.025, 0.004),
                                 "observer": s(0.018, 0.0025), "residual": s(0.02, 0.003)},
                     "compare": {"residual - integral_tuned": better,
                                 "residual - controller": better,
                                 "residual - observer": worse}}}
    c = rt.against_best(results["c"], "residual")
    assert {c[m]["baseline"] for m in rt.METRICS} == {"observer"}
    assert rt.verdict("c", c) == "loss"
    lines = rt.table(results).splitlines()
    assert lines[0].startswith("| cell | controller | tuned integral | observer | learned")
    assert lines[2].startswith("| c | 60 / 50 | 25 / 4 | 18 / 2.5 | 20 / 3 | +2 [+1, +3] "
                               "(+10 %, vs observer)")
    assert lines[2].count("|") == lines[1].count("|")


def test_the_readme_summary_has_the_observer_column_when_flown():
    """The short table shows the observer beside the other two baselines, and its line names
    the three it counts wins against (issue 29 item 2)."""
    def s(w, ss):
        return {"rms_pos": {"mean": w, "lo": w - 1e-3, "hi": w + 1e-3},
                "ss_rms_pos": {"mean": ss, "lo": ss - 1e-4, "hi": ss + 1e-4},
                "success": {"mean": 1.0, "lo": 0.93, "hi": 1.0}}

    win = {m: _d(-1e-3, -2e-3, -5e-4) for m in rt.METRICS}
    lose = {m: _d(1e-3, 5e-4, 2e-3, base="observer") for m in rt.METRICS}
    cell = {"summary": {"controller": s(0.06, 0.05), "integral_tuned": s(0.025, 0.004),
                        "observer": s(0.018, 0.0025), "residual": s(0.02, 0.003)},
            "compare": {"residual - integral_tuned": win, "residual - controller": win,
                        "residual - observer": lose}}
    run = {"suites": {"paper": {"cells": ["a"]}}, "results": {"a": cell}}
    lines = rt.summary(run).splitlines()
    assert lines[0] == ("| cell | the paper's controller | tuned integral | observer | learned "
                        "residual | success % | verdict |")
    assert lines[2] == "| a | 60 / 50 | 25 / 4 | 18 / 2.5 | 20 / 3 | 100 [93, 100] | loss |"
    assert lines[1].count("|") == lines[0].count("|") == lines[2].count("|")
    assert lines[-1].startswith("Wins in 0 of 1 cells against the better of the controller, "
                                "the tuned integral and the observer (paper 0 of 1)")


def test_the_shipped_row_is_found_under_whatever_name_the_run_flew_it():
    """A run that flew the shipped file as an ``--extra-model`` (and another file as
    ``residual``) shows the shipped row; a run that did not fly it falls back to ``residual``."""
    extra = {"models": {"residual": {"path": "models/residual_other.npz"},
                        "stress": {"path": rt.SHIPPED}}}
    assert rt.shipped_policy(extra) == "stress"
    assert rt.shipped_policy({"models": {"residual": {"path": rt.SHIPPED}}}) == "residual"
    assert rt.shipped_policy({"models": {"x": {"path": "models/x.npz"}}}) == "residual"


def test_readme_sb3_table_is_the_committed_held_out_run_and_every_run_beats_its_start():
    """The README's SB3 table is what ``--against-start`` makes of the committed 200-episode
    held-out run (``models/residual_teacher_heldout``), that run flew the shipped
    ``residual_teacher.npz`` as s1, and what the README says of it holds in the data: in every
    cell every run's mean whole-episode difference to the observer is negative at no lower
    success rate (but one episode of 200 for s2 in n6_saturated); its t interval lies below
    zero but in ring_spread and s1's paper_robust (whose steady-state interval does); in
    ring_spread, where the mean is decided by a few episodes, most episodes are better (a
    one-sided signed-rank test, scipy's, p < 1e-25), and on a second block of 400 episodes
    every run's intervals lie below zero on both metrics."""
    from scipy.stats import wilcoxon

    path = MODEL_DIR / "residual_teacher_heldout" / "results.json"
    run = json.loads(path.read_text())
    runs = ["s0", "s1", "s2"]
    text = rt.start_table(run["results"], "observer", runs)
    assert rt.readme_table(ROOT / "README.md", rt.AGAINST_START) == text
    assert rt.main([str(path), "--against-start", "observer", *runs]) == text
    assert run["models"]["s1"]["path"] == "models/residual_teacher.npz"
    assert run["models"]["s1"]["sha256"] == hashlib.sha256(
        (MODEL_DIR / "residual_teacher.npz").read_bytes()).hexdigest()
    for cell, res in run["results"].items():
        assert res["seeds"] == [3_100_000, 3_100_199], cell
        for p in runs:
            d = res["compare"][f"{p} - observer"]["rms_pos"]
            assert d["mean"] < 0 and d["n"] == 200, (cell, p, d)
            if cell == "ring_spread":
                diff = np.subtract(res["episodes"][p]["rms_pos"],
                                   res["episodes"]["observer"]["rms_pos"])
                assert wilcoxon(diff, alternative="less").pvalue < 1e-25
            elif (cell, p) == ("paper_robust", "s1"):
                assert res["compare"][f"{p} - observer"]["ss_rms_pos"]["hi"] < 0
            else:
                assert d["hi"] < 0, (cell, p, d)
            success = {q: res["summary"][q]["success"]["mean"] for q in (p, "observer")}
            lost = 1 / 200 if (cell, p) == ("n6_saturated", "s2") else 0.0  # the README's one
            assert success[p] >= success["observer"] - lost - 1e-12, (cell, p, success)
    # ring_spread's second, independent block (400 episodes, seeds 3 100 200 + k): apart
    spread = json.loads((path.parent / "spread_400" / "results.json").read_text())
    res = spread["results"]["ring_spread"]
    assert res["seeds"] == [3_100_200, 3_100_599] and spread["models"]["s1"] == run["models"]["s1"]
    for p in runs:
        for metric in ("rms_pos", "ss_rms_pos"):
            d = res["compare"][f"{p} - observer"][metric]
            assert d["hi"] < 0 and d["n"] == 400, (p, metric, d)
        assert res["summary"][p]["success"]["mean"] >= res["summary"]["observer"]["success"]["mean"]
    with pytest.raises(SystemExit):
        rt.main([str(path), "--against-start", "observer"])
