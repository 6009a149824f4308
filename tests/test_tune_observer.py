"""``train/tune_observer.py``'s options beyond the shipped tuning: the wider torque-clamp
grids and the added cells reach the flown controllers, bad values are refused by name, and
with no option the sweep is the one that wrote ``observer_tuned.yaml``.  No flights: ``score``
is replaced by a recorder of what it was asked to fly."""

import csv
import itertools

import pytest
import yaml

from baselines.integral import IntegralGains
from baselines.observer import ObserverGains
from train import tune_observer as to
from train.tune_integral import TUNED_PATH, load_gains


def test_no_option_is_the_shipped_tuning():
    """The default grid is the one ``observer_tuned.yaml`` records (its cells, its 22 unique
    candidates = 3 x 3 x 2 of the first stage + the 6 of the second, less the 2 repeats)."""
    grid = to.make_grid(to.Args())
    assert grid == to.Grid() and grid.is_default
    assert (to.CUTOFFS, to.LEAKS, to.TORQUE_LIMITS) == ((2.0, 3.0, 5.0), (0.5, 1.0, 2.0),
                                                         (0.5, 1.0))
    want = [ObserverGains(cutoff_hz=c, leak=lk, torque_limit=t) for c, lk, t in
            itertools.product((2.0, 3.0, 5.0), (0.5, 1.0, 2.0), (0.5, 1.0))]
    assert to.candidates(grid) == want == to.candidates()
    tuned = load_gains(TUNED_PATH)
    assert to.integrals(grid, tuned) == [tuned]
    shipped = yaml.safe_load(to.OBSERVER_PATH.read_text())["sweep"]
    assert [c.name for c in to.tuning_cells(grid.cells)] == shipped["cells"]
    assert shipped["command"] == to._command(to.Args())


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
    (["--torque-limits", "2"], "the shipped observer YAML is the default grid's"),
])
def test_bad_options_are_refused_by_name(argv, message, capsys, monkeypatch):
    """Every bad value exits 2 naming its option and range before anything flies; a changed
    grid may not overwrite the shipped YAML (the default ``--out``)."""
    monkeypatch.setattr(to, "sweep", lambda args: pytest.fail("flew despite a bad option"))
    with pytest.raises(SystemExit) as err:
        to.main(argv + ["--no-progress-bar"])
    assert err.value.code == 2
    assert message in capsys.readouterr().err


def test_the_wide_grid_reaches_the_flown_controllers(tmp_path, monkeypatch):
    """With ``--torque-limits 1 2 --integral-torque-limits 0.6 2 --cells random_layout``,
    every (observer, integral) pair of the first stage is flown once, on the five cells, by
    a controller that carries both clamps; the second stage keeps the first stage's best
    integral; the YAML records the chosen integral and the CSV each candidate's clamp."""
    flown = []
    objective = {(1.0, 0.6): 3.0, (1.0, 2.0): 2.0, (2.0, 0.6): 4.0, (2.0, 2.0): 1.0}

    def fake_score(integral, cells, seeds, make):
        policy = make(cells[0].config())
        g, ki = policy.observer, policy.integral
        assert ki is integral
        flown.append((g, ki, [c.name for c in cells], seeds))
        base = objective[(g.torque_limit, ki.torque_limit)]
        # the second stage: the leak x0.5 and integral_seen True score below the first's best
        bonus = 0.5 if (g.leak == 0.5 and g.integral_seen) else 0.0
        return {"random_layout_rms": base, "objective": base - bonus}

    monkeypatch.setattr("train.tune_integral.score", fake_score)
    out = tmp_path / "wide.yaml"
    gains = to.main(["--cutoffs", "2", "--leaks", "1", "--torque-limits", "1", "2",
                     "--integral-torque-limits", "0.6", "2", "--cells", "random_layout",
                     "--episodes", "2", "--out", str(out), "--no-progress-bar"])
    tuned = load_gains(TUNED_PATH)
    first = [(g.torque_limit, ki.torque_limit) for g, ki, _, _ in flown[:4]]
    assert first == [(1.0, 0.6), (1.0, 2.0), (2.0, 0.6), (2.0, 2.0)]
    assert all(ki == IntegralGains(tuned.kip, tuned.kiR, tuned.force_limit, ki.torque_limit,
                                   tuned.kip_z) for _, ki, _, _ in flown)
    assert all(cells == ["paper_robust", "n6", "wind", "ring_jitter", "random_layout"]
               and seeds == [to.TUNE_SEED, to.TUNE_SEED + 1] for _, _, cells, seeds in flown)
    second = flown[4:]
    assert len(second) == 5  # 6 refinements, one the first stage's best itself
    assert all(g.torque_limit == 2.0 and ki.torque_limit == 2.0 for g, ki, _, _ in second)
    assert gains == ObserverGains(cutoff_hz=2.0, leak=0.5, torque_limit=2.0)

    doc = yaml.safe_load(out.read_text())
    assert doc["integral"]["torque_limit"] == 2.0 and doc["integral"]["kiR"] == tuned.kiR
    assert doc["sweep"]["cells"][-1] == "random_layout"
    assert "--integral-torque-limits 0.6 2 --cells random_layout" in doc["sweep"]["command"]
    assert to.load_observer(out) == gains
    rows = list(csv.DictReader((tmp_path / "observer_sweep.csv").open()))
    assert len(rows) == 9
    assert [(float(r["torque_limit"]), float(r["integral_torque_limit"])) for r in rows[:4]] \
        == first
    assert "integral" not in rows[0]


def test_the_benchmark_flies_the_candidates_integral(tmp_path):
    """``benchmarks/observer_clamps.py`` reads a tuner YAML's ``integral`` section when it has
    one (else the tuned integral) and refuses a bad one naming the file and the field."""
    from benchmarks.observer_clamps import candidate_gains
    from cotransport_env.config import ConfigError

    tuned = load_gains(TUNED_PATH)
    shipped = candidate_gains(str(to.OBSERVER_PATH))
    assert shipped == (tuned, to.load_observer())
    wide = tmp_path / "wide.yaml"
    wide.write_text(yaml.safe_dump({"observer": {"torque_limit": 2.0},
                                    "integral": {"kip": 1.0, "kiR": 14.0, "torque_limit": 2.0}}))
    ki, g = candidate_gains(str(wide))
    assert ki == IntegralGains(kip=1.0, kiR=14.0, torque_limit=2.0) and g.torque_limit == 2.0
    wide.write_text(yaml.safe_dump({"observer": {}, "integral": {"kip": 1.0, "torque": 2}}))
    with pytest.raises(ConfigError, match="wide.yaml: integral: .*torque"):
        candidate_gains(str(wide))
