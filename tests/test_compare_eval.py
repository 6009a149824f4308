"""benchmarks/compare_eval.py: equal means pass, a moved mean fails, --common skips the cells
only the reference holds (and names them)."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "compare_eval.py"


def _results(path, cells):
    summary = {cell: {"summary": {p: {"rms_pos": {"mean": v}} for p, v in policies.items()}}
               for cell, policies in cells.items()}
    path.write_text(json.dumps({"results": summary}))
    return str(path)


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def test_common_cells_are_compared_and_the_others_named(tmp_path):
    ref = _results(tmp_path / "ref.json", {"hard": {"controller": 0.2, "stress": 0.07},
                                           "paper_8quad": {"controller": 0.001}})
    same = _results(tmp_path / "same.json", {"hard": {"controller": 0.2, "stress": 0.07}})
    moved = _results(tmp_path / "moved.json", {"hard": {"controller": 0.2, "stress": 0.0701}})
    out = _run(ref, same, "--common", "--tol", "0")
    assert out.returncode == 0 and "only in the reference: paper_8quad" in out.stdout
    assert "2 means compared" in out.stdout
    out = _run(ref, moved, "--common", "--tol", "0")
    assert out.returncode == 1 and "differs: hard stress rms_pos 0.07 0.0701" in out.stdout
    assert _run(ref, moved, "--common", "--tol", "1e-3").returncode == 0
    assert _run(ref, same).returncode != 0  # without --common a missing cell is an error
