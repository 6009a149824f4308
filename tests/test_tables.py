"""The report's tables of the planner on random worlds and Algorithm 1 on random courses: the
committed copy (docs/reproduce/tables) is what its command makes, and meets issue 20's
acceptance."""

import json
from pathlib import Path

import numpy as np
import pytest

from cotransport_env.report import tables

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "reproduce" / "tables"
PLANNER_KEYS = ("blocked", "kinds", "slack_m", "certificate", "resolution_m", "success",
                "waypoints", "duration_s", "clearance_m", "corridor_m", "wrench_violation")
RUN_KEYS = ("t_max_s", "total_s", "success", "segments", "duration_s", "corridor_m",
            "wrench_violation")


def committed() -> dict:
    return json.loads((COMMITTED / "tables.json").read_text())


def same(new: dict, old: dict, keys: tuple[str, ...]) -> None:
    """Equal on ``keys`` (floats to 1e-6 relative: the machine's last bits), seconds aside."""
    assert set(keys) & set(new) == set(keys) & set(old)
    for k in set(keys) & set(new):
        if isinstance(old[k], float):
            np.testing.assert_allclose(new[k], old[k], rtol=1e-6, atol=1e-12, err_msg=k)
        else:
            assert new[k] == old[k], k


def test_the_committed_markdown_is_its_json_and_names_its_command():
    result = committed()
    assert result["command"] == tables.FULL_COMMAND
    assert (COMMITTED / "tables.md").read_text() == tables.markdown(result)
    assert [r["seed"] for r in result["planner"]] == list(range(50))
    assert [r["seed"] for r in result["algorithm1"]] == list(range(10))


def test_the_committed_tables_meet_the_acceptance():
    """Every world the voxel check calls connected is solved, every blocked one certified;
    the dense checks hold; Algorithm 1 succeeds at every T_max on every course, its totals
    within 2 % and a looser T_max never worse.  (The seconds are the machine's: the
    benchmark's, not an acceptance.)"""
    result = committed()
    s = result["planner_summary"]
    assert s["found_every_feasible"] and s["certified_every_blocked"] and s["labels_agree"]
    assert s["dense_checks_hold"]
    for course in result["algorithm1"]:
        runs = course["runs"]
        assert all(r["success"] for r in runs), course["seed"]
        assert course["spread"] <= 0.02, course["seed"]
        totals = [r["total_s"] for r in runs]
        assert all(b <= a * (1 + 1e-5) for a, b in zip(totals, totals[1:], strict=False)), totals
        assert max(r["corridor_m"] for r in runs) <= tables.CORRIDOR


def test_a_blocked_world_regenerated_is_the_committed_row():
    """World 2 is blocked by construction and certified in milliseconds: its row again."""
    old = next(r for r in committed()["planner"] if r["seed"] == 2)
    assert old["blocked"] and old["certificate"] == "disconnected"
    same(tables.planner_world(2), old, PLANNER_KEYS)


def test_bad_counts_are_named():
    args = tables.parser().parse_args(["--worlds", "-1"])
    with pytest.raises(ValueError, match=r"--worlds = -1 .*>= 0"):
        tables.run(args, progress=False)


@pytest.mark.slow
def test_rows_regenerated_by_the_command_match_the_committed(tmp_path):
    """The command again on world 1 (solved in about 10 s) and course 1: the same rows."""
    new = tables.main(["--out", str(tmp_path), "--worlds", "1", "--first-world", "1",
                       "--courses", "1", "--first-course", "1"])
    old = committed()
    same(new["planner"][0], old["planner"][1], PLANNER_KEYS)
    for a, b in zip(new["algorithm1"][0]["runs"], old["algorithm1"][1]["runs"], strict=True):
        same(a, b, RUN_KEYS)
    text = (tmp_path / "tables.md").read_text()
    assert f"`{tables.COMMAND} --out {tmp_path} --worlds 1 --first-world 1" in text
