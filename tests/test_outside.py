"""train/outside.py: the scenarios outside cotransport_env/data/configs/ load, and its smoke mode
writes its table."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cotransport_env.trajectory import ORIGIN  # noqa: E402
from train import outside  # noqa: E402
from train.common import UsageError  # noqa: E402
from train.evaluation import outside_run  # noqa: E402
from train.evaluation.scoring import evaluate_suite  # noqa: E402
from train.evaluation.suite import worst_hover_fraction  # noqa: E402


def test_every_scenario_loads_and_is_flyable():
    suite = outside_run.outside_suite([], 30)
    cells = {c.name: c for c in suite.cells}
    assert len(cells) == 22 and suite.episodes == 30
    assert cells["n20"].config().attachments.num_quadrotors == 20
    assert np.isclose(worst_hover_fraction(cells["n5_fmax_min"].config()), 2 * 9.8 / (20 * 1.04))
    assert 0.94 < worst_hover_fraction(cells["n5_fmax_min"].config()) < 0.95
    wind = cells["wind_const_x"].config().disturbances
    assert wind.wind_force == (0.3, 0.0, 0.0) and wind.gust_std == 0.0
    course = outside_run.authors_course()  # starts at our origin, ends 21.4 s later at +(0, 7, -1)
    np.testing.assert_allclose(course.evaluate(np.array([0.0]))[0], ORIGIN, atol=1e-9)
    np.testing.assert_allclose(course.evaluate(np.array([30.0]))[0], ORIGIN + [0, 7, -1],
                               atol=1e-9)
    assert course.duration == pytest.approx(21.4154614) and \
        cells["authors_course"].config().sim.max_steps * 0.01 > course.duration
    with pytest.raises(UsageError, match="--only nope: unknown scenario; allowed: n9_r0.6"):
        outside_run.outside_suite(["nope"], 2)
    with pytest.raises(ValueError, match=r"trajectories for \['nope'\]: not cells"):
        evaluate_suite(suite, {}, 2, trajectories={"nope": course}, progress=False)


def test_smoke_run_prints_and_writes_the_table(tmp_path, capsys):
    results = outside.main(["--smoke", "--out", str(tmp_path), "--no-progress-bar"])
    (cell, res), = results.items()
    assert cell == outside_run.SCENARIOS[0].name and res["seeds"] == [5_000_000, 5_000_001]
    assert all(c["n"] == 2 for pair in res["compare"].values() for c in pair.values())
    table = (tmp_path / "table.md").read_text()
    assert table.strip() in capsys.readouterr().out and f"| {cell} |" in table
    data = json.loads((tmp_path / "results.json").read_text())  # strict JSON
    assert data["args"]["episodes"] == 2 and data["args"]["steps"] == 50
    assert data["models"]["residual"]["path"] == "models/residual_teacher.npz"
    assert data["models"]["integral_tuned"]["path"] == "configs/baselines/integral_tuned.yaml"
    assert "success %" in (tmp_path / "table.txt").read_text()
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary file
