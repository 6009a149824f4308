"""``train/tune_observer.py``: the grid of the shipped tuning (the observer's clamps crossed
with the integral's torque clamp and ``integral_seen``), the per-cell episode counts, the
geometric-mean objective, the second stage around the first's best, and bad options refused by
name.  No flights: ``train.tune_integral.score`` is replaced by a recorder of what it was asked
to fly."""

import csv
import dataclasses
import itertools
import math

import pytest
import yaml

from baselines.integral import IntegralGains
from baselines.observer import ObserverBase, ObserverGains
from train import tune_observer as to
from train.tune_integral import TUNED_PATH, load_gains


def test_no_option_is_the_shipped_tuning():
    """The default grid is the one ``observer_tuned.yaml`` records: its command, its cells,
    each cell's seeds, and 2 x 3 x 3 x 2 observer gains x the two integral clamps."""
    grid = to.make_grid(to.Args())
    assert grid == to.Grid() and grid.is_default
    want = [ObserverGains(cutoff_hz=c, leak=lk, torque_limit=t, integral_seen=seen)
            for c, lk, t, seen in itertools.product((2.0, 3.0), (1.0, 2.0, 4.0),
                                                    (1.0, 2.0, 3.0), (True, False))]
    assert to.candidates(grid) == want
    tuned = load_gains(TUNED_PATH)
    assert to.integrals(grid, tuned) == [dataclasses.replace(tuned, torque_limit=t)
                                         for t in (0.6, 2.0)]
    shipped = yaml.safe_load(to.OBSERVER_PATH.read_text())["sweep"]
    cells = [c.name for c in to.tuning_cells(grid.cells)]
    assert cells == shipped["cells"] == ["paper_robust", "n6", "wind", "ring_jitter",
                                         "ring_spread", "random_layout", "n5_saturated"]
    assert shipped["seeds"] == {c: f"{to.TUNE_SEED} .. {to.TUNE_SEED + len(grid.seeds(c)) - 1}"
                                for c in cells}
    assert [len(grid.seeds(c)) for c in cells] == [8, 8, 8, 24, 24, 24, 8]
    assert shipped["command"] == to._command(to.Args()) == to._command(to.Args(jobs=2))


def test_the_shipped_yaml_is_its_sweeps_best():
    """The shipped YAML's gains and integral are the CSV's row of lowest objective, that
    objective is the geometric mean of its cells (recomputed here), and the evaluation's
    ``observer`` row flies exactly that pair."""
    from cotransport_env.config import load_config
    from train.evaluation.run import make_policies

    doc = yaml.safe_load(to.OBSERVER_PATH.read_text())
    rows = list(csv.DictReader(to.OBSERVER_PATH.with_name("observer_sweep.csv").open()))
    assert len(rows) == doc["sweep"]["candidates"]
    best = min(rows, key=lambda r: float(r["objective"]))
    base = to.load_observer_base()
    for name, v in dataclasses.asdict(base.observer).items():
        assert str(v) == best[name]
    assert float(best["integral_torque_limit"]) == base.integral.torque_limit
    cells = doc["sweep"]["cells"]
    for r in rows:
        per_cell = [(float(r[f"{c}_rms"]) + float(r[f"{c}_ss_rms"])) / 2 for c in cells]
        geo = math.prod(per_cell) ** (1 / len(per_cell))
        assert float(r["objective"]) == pytest.approx(geo, rel=2e-5)
    policy = make_policies(["observer"], {})["observer"](load_config("paper_robust"))
    assert policy.observer == base.observer and policy.integral == base.integral
    tuned = load_gains(TUNED_PATH)
    assert dataclasses.replace(base.integral, torque_limit=tuned.torque_limit) == tuned


def test_objective_is_the_geometric_mean():
    """Halving one cell's error and doubling another's leaves the objective unchanged (an
    arithmetic mean would follow the larger cell)."""
    m = {"a_rms": 0.02, "a_ss_rms": 0.004, "b_rms": 0.4, "b_ss_rms": 0.2}
    assert to.objective(m, ["a", "b"]) == pytest.approx(math.sqrt(0.012 * 0.3))
    moved = {"a_rms": 0.01, "a_ss_rms": 0.002, "b_rms": 0.8, "b_ss_rms": 0.4}
    assert to.objective(moved, ["a", "b"]) == pytest.approx(to.objective(m, ["a", "b"]))


@pytest.mark.parametrize("argv, message", [
    (["--torque-limits", "1", "-0.5"], "--torque-limits '-0.5'; allowed: finite numbers >= 0"),
    (["--torque-limits", "nan"], "--torque-limits 'nan'; allowed: finite numbers >= 0"),
    (["--integral-torque-limits", "two"],
     "--integral-torque-limits 'two'; allowed: finite numbers >= 0"),
    (["--integral-torque-limits", "inf"],
     "--integral-torque-limits 'inf'; allowed: finite numbers >= 0"),
    (["--cutoffs", "0"], "--cutoffs '0'; allowed: finite numbers > 0"),
    (["--leaks", "-1"], "--leaks '-1'; allowed: finite numbers >= 0"),
    (["--cells", "wind"], "--cells 'wind'; allowed: cells of the stress suite not tuned on"),
    (["--cells", "moon"], "--cells 'moon'; allowed: cells of the stress suite not tuned on"),
    (["--layout-episodes", "0"], "--layout-episodes 0; allowed: an integer >= 1"),
    (["--jobs", "0"], "--jobs 0; allowed: an integer >= 1"),
    (["--episodes", "0"], "--episodes 0; allowed: an integer >= 1"),
    (["--torque-limits", "2"], "the shipped observer YAML is the default grid's"),
    (["--layout-episodes", "4"], "the shipped observer YAML is the default grid's"),
])
def test_bad_options_are_refused_by_name(argv, message, capsys, monkeypatch):
    """Every bad value exits 2 naming its option and range before anything flies; a changed
    grid or episode count may not overwrite the shipped YAML (the default ``--out``)."""
    monkeypatch.setattr(to, "sweep", lambda args: pytest.fail("flew despite a bad option"))
    with pytest.raises(SystemExit) as err:
        to.main(argv + ["--no-progress-bar"])
    assert err.value.code == 2
    assert message in capsys.readouterr().err


def test_the_grid_reaches_the_flown_controllers(tmp_path, monkeypatch):
    """A small grid: every (observer, integral) pair of the first stage is flown once, each
    cell on its own seeds (the layout cells on ``--layout-episodes``), by a controller that
    carries both gains; the second stage varies the leak and the estimate's clamp around the
    first stage's best, on its integral; the YAML records the chosen pair, the CSV each
    candidate's integral clamp."""
    flown = []
    first_stage = {(1.0, 0.6): 3.0, (1.0, 2.0): 2.0, (2.0, 0.6): 4.0, (2.0, 2.0): 1.0}

    def fake_score(integral, cells, seeds, make):
        (cell,) = cells
        policy = make(cell.config())
        g, ki = policy.observer, policy.integral
        assert ki is integral
        flown.append((g, ki, cell.name, seeds))
        err = first_stage.get((g.torque_limit, ki.torque_limit), 1.0)
        err *= 1.0 if g.integral_seen else 1.5
        if (g.leak, g.torque_limit) == (0.5, 2.5):  # a second-stage neighbour scores best
            err = 0.5
        return {f"{cell.name}_rms": err, f"{cell.name}_ss_rms": err, "objective": -1.0}

    monkeypatch.setattr("train.tune_integral.score", fake_score)
    out = tmp_path / "small.yaml"
    gains = to.main(["--cutoffs", "2", "--leaks", "1", "--torque-limits", "1", "2",
                     "--integral-torque-limits", "0.6", "2", "--cells", "random_layout",
                     "--episodes", "2", "--layout-episodes", "3", "--out", str(out),
                     "--no-progress-bar"])
    tuned = load_gains(TUNED_PATH)
    cells = ["paper_robust", "n6", "wind", "ring_jitter", "random_layout"]
    candidates = [(g, ki) for i, (g, ki, _, _) in enumerate(flown) if i % len(cells) == 0]
    assert len(flown) == len(cells) * len(candidates)
    assert [(g.torque_limit, g.integral_seen, ki.torque_limit) for g, ki in candidates[:8]] \
        == [(t, seen, it) for t, seen, it in itertools.product((1.0, 2.0), (True, False),
                                                               (0.6, 2.0))]
    assert all(ki == dataclasses.replace(tuned, torque_limit=ki.torque_limit)
               for _, ki, _, _ in flown)
    for i, (_, _, cell, seeds) in enumerate(flown):
        assert cell == cells[i % len(cells)]
        n = 3 if cell in ("ring_jitter", "random_layout") else 2
        assert seeds == [to.TUNE_SEED + k for k in range(n)]
    second = candidates[8:]
    assert len(second) == 8  # 3 x 3 refinements, one the first stage's best itself
    assert all(ki.torque_limit == 2.0 and g.integral_seen and g.cutoff_hz == 2.0
               for g, ki in second)
    assert sorted((g.leak, g.torque_limit) for g, _ in second) == sorted(
        (lk, t) for lk, t in itertools.product((0.5, 1.0, 2.0), (1.5, 2.0, 2.5))
        if (lk, t) != (1.0, 2.0))
    assert gains == ObserverGains(cutoff_hz=2.0, leak=0.5, torque_limit=2.5)

    doc = yaml.safe_load(out.read_text())
    assert doc["integral"]["torque_limit"] == 2.0 and doc["integral"]["kiR"] == tuned.kiR
    assert doc["sweep"]["cells"] == cells
    assert doc["sweep"]["seeds"]["random_layout"] == f"{to.TUNE_SEED} .. {to.TUNE_SEED + 2}"
    assert "--episodes 2 --layout-episodes 3" in doc["sweep"]["command"]
    assert "--integral-torque-limits 0.6 2 --cells random_layout" in doc["sweep"]["command"]
    assert doc["sweep"]["tuned"]["objective"] == 0.5
    assert to.load_observer_base(out) == ObserverBase(
        dataclasses.replace(tuned, torque_limit=2.0), gains)
    rows = list(csv.DictReader((tmp_path / "observer_sweep.csv").open()))
    assert len(rows) == 16
    assert [float(r["integral_torque_limit"]) for r in rows[:8]] == [0.6, 2.0] * 4
    assert float(rows[1]["objective"]) == pytest.approx(2.0)  # (1, seen, 2): all cells 2
    assert float(rows[3]["objective"]) == pytest.approx(3.0)  # the same unseen: x 1.5


def test_load_observer_base_reads_the_integral_section(tmp_path):
    """A tuner YAML's ``integral`` section is the base's integral; without one, the tuned
    integral's gains (an older YAML); a bad one is refused naming the file and the field."""
    from cotransport_env.config import ConfigError

    old = tmp_path / "old.yaml"
    old.write_text(yaml.safe_dump({"observer": {"torque_limit": 2.0}}))
    assert to.load_observer_base(old) == ObserverBase(load_gains(TUNED_PATH),
                                                      ObserverGains(torque_limit=2.0))
    wide = tmp_path / "wide.yaml"
    wide.write_text(yaml.safe_dump({"observer": {"torque_limit": 2.0},
                                    "integral": {"kip": 1.0, "kiR": 14.0, "torque_limit": 2.0}}))
    base = to.load_observer_base(wide)
    assert base.integral == IntegralGains(kip=1.0, kiR=14.0, torque_limit=2.0)
    assert base.observer.torque_limit == 2.0
    wide.write_text(yaml.safe_dump({"observer": {}, "integral": {"kip": 1.0, "torque": 2}}))
    with pytest.raises(ConfigError, match="wide.yaml: integral: .*torque"):
        to.load_observer_base(wide)
