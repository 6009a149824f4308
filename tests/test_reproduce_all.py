"""The one-command reproduction runs end to end (reduced) and its numbers are the truths it
claims: Proposition 1 exact, the closed-form allocation equal to the LPs, no collisions."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from cotransport_env.report.reproduce import main

ROOT = Path(__file__).resolve().parents[1]


def broken_links(md_file: Path) -> list[str]:
    """The relative link and image targets of a Markdown file that do not exist beside it."""
    targets = re.findall(r"\]\(([^)\s]+)\)", md_file.read_text())
    return [t for t in targets if "://" not in t and not t.startswith("#")
            and not (md_file.parent / t.split("#")[0]).exists()]


def test_the_committed_reports_links_resolve():
    """Issue 30 item 5: every link of the shipped report and tables names a file there."""
    for md in sorted((ROOT / "docs" / "reproduce").rglob("*.md")):
        assert broken_links(md) == [], md


@pytest.mark.slow
def test_reduced_reproduction(tmp_path):
    report = main(["--out", str(tmp_path), "--quick"])
    assert report["fig4_max_error_in_band_Nm"] < 1e-12
    p1 = report["proposition1"]
    assert p1["pairs"] > 20 and p1["max_error_Nm"] < 1e-12
    lp = report["allocation_vs_lp"]
    assert lp["feasibility_agrees"] == lp["problems"] and lp["feasible"] > 0
    assert lp["max_endpoint_error_Nm"] < 1e-7
    for rows in report["course"].values():
        for c in rows.values():
            assert c["collision_free"] == c["seeds"] and c["min_clearance_m"] > 0
    for name in ("fig4_pair_torque.png", "fig5-7/fig5_trajectory.png", "fig8_tracking.png",
                 "fig9_errors.png", "fig10_course.png", "fig11_errors.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
        assert name in report["figures"]
    md = (tmp_path / "report.md").read_text()
    assert broken_links(tmp_path / "report.md") == []  # issue 30: tables/tables.md was one
    assert "python -m cotransport_env.report.reproduce --out" in md
    assert "| nominal | paper's controller | 2/2 |" in md
    assert "python -m cotransport_env.report.tables --out" in md and "| 2 | under |" in md
    assert json.loads((tmp_path / "report.json").read_text())["command"] == report["command"]
    bands = np.load(tmp_path / "bands.npz")
    assert {"fig9/paper's controller/pos_error/mean", "fig11/paper's controller/att_error/high"
            } <= set(bands.files)
