"""train/readme_table.py: the verdicts by hand, and the README's table is the suite run's."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from train import readme_table as rt  # noqa: E402


def _d(mean, lo, hi, rel=0.0, base="integral_tuned"):
    return {"mean": mean, "lo": lo, "hi": hi, "relative": rel, "baseline": base}


@pytest.mark.parametrize("whole, ss, want", [
    (_d(-2e-3, -3e-3, -1e-3), _d(-1e-4, -2e-4, -1e-5), "win"),
    (_d(-2e-3, -3e-3, -1e-3), _d(1e-4, -2e-4, 3e-4), "not apart"),
    (_d(-2e-3, -3e-3, -1e-3), _d(1e-3, 5e-4, 2e-3), "loss"),
    (_d(1e-5, 1e-5, 1e-5, 0.04), _d(-1e-5, -1e-5, -1e-5, -0.1), "win (within +5 %)"),
    (_d(1e-5, 1e-5, 1e-5, 0.06), _d(-1e-5, -1e-5, -1e-5, -0.1), "loss (over +5 %)"),
])
def test_verdicts(whole, ss, want):
    assert rt.verdict("cell", {"rms_pos": whole, "ss_rms_pos": ss}) == want


def test_table_row_by_hand():
    s = lambda w, ss: {"rms_pos": {"mean": w}, "ss_rms_pos": {"mean": ss}}  # noqa: E731
    results = {"c": {"summary": {"controller": s(0.06, 0.05), "integral_tuned": s(0.025, 0.004),
                                 "residual": s(0.02, 0.003)},
                     "compare": {"residual - best": {
                         "rms_pos": _d(-0.005, -0.006, -0.004, -0.2),
                         "ss_rms_pos": _d(-0.001, -0.0015, -0.0005, -0.25)}}}}
    row = rt.table(results).splitlines()[2]
    assert row == ("| c | 60 / 50 | 25 / 4 | 20 / 3 | -5 [-6, -4] (-20 %, vs integral_tuned) | "
                   "-1 [-1.5, -0.5] (-25 %, vs integral_tuned) | win | n/a | n/a |")
    gap = {m: {"reference_mean": r, "share": sh}
           for m, r, sh in (("rms_pos", 0.015, 0.5), ("ss_rms_pos", 0.001, float("nan")))}
    results["c"]["gap_closed"] = {"residual": gap}
    assert rt.table(results).splitlines()[2].endswith("| win | 15 / 1 | 50 % / n/a |")


def test_readme_shows_the_committed_suite_run(tmp_path):
    """The README's table is exactly what readme_table.py makes of the shipped results.json,
    and --update writes it between the markers."""
    results = json.loads((ROOT / "models" / "residual_eval" / "results.json").read_text())
    want = rt.table(results["results"])
    assert rt.readme_table(ROOT / "README.md") == want
    copy = tmp_path / "README.md"
    copy.write_text(f"x\n{rt.START}\nold\n{rt.END}\ny\n")
    rt.update(copy, want)
    assert rt.readme_table(copy) == want and copy.read_text().startswith("x\n")
