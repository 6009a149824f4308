"""The suite files (``train/evaluation/suite.py``): the shipped suites load and every cell is
flyable, every field is checked with its range before anything flies, a random cell's course
groups, and the suite seeds with the warning on seeds a model has seen."""

import warnings

import numpy as np
import pytest

from cotransport_env.config import ConfigError
from cotransport_env.sim.simulator import TransportSim
from train.common import SUITE_SEED
from train.evaluation.scoring import evaluate_suite
from train.evaluation.suite import (
    Cell,
    SeenSeedWarning,
    Suite,
    check_seeds,
    load_suite,
    suite_names,
    worst_hover_fraction,
)


def test_shipped_suites_load_and_every_cell_is_flyable():
    assert {"paper", "generalisation"} <= set(suite_names())
    gen = {c.name: c for c in load_suite("generalisation").cells}
    assert np.isclose(worst_hover_fraction(gen["n6"].config()), 2.0 * 9.8 / (24 * 0.9))  # 91 %
    sizes = {gen[k].config().attachments.num_quadrotors for k in ("n6", "n12", "n16")}
    assert sizes == {6, 12, 16}
    refs = {gen[k].config().reference.name for k in ("circle", "waypoints", "random")}
    assert refs == {"circle", "fig5", "random"}
    for cell in gen.values():  # each keeps paper_robust's noise, perturbation, initial error
        cfg = cell.config()
        assert cfg.noise.position == 0.02 and cfg.attachments.perturbation_radius == 0.05
        assert cfg.initial.position_error == 0.1 and worst_hover_fraction(cfg) < 0.92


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
    monkeypatch.setattr("train.evaluation.scoring.run_episodes",
                        lambda *a, **k: pytest.fail("flown"))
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
