"""The stress suite (cotransport_env/data/configs/suites/stress.yaml) holds what issue 18 item 2
asks for, and every cell validates."""

import math
import warnings

import numpy as np
import pytest

from cotransport_env.config import ConfigError, load_config, with_overrides
from train.evaluation.suite import HOVER_LIMIT, check_flyable, load_suite, worst_hover_fraction


@pytest.fixture(scope="module")
def cells():
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        suite = load_suite("stress")
    drawn = [str(w.message) for w in record if "drawn per episode" in str(w.message)]
    assert len(drawn) == 3, "one warning per drawn-layout cell, naming its torque imbalance"
    assert all(" N m, largest " in m for m in drawn)
    odd = [str(w.message) for w in record if "robots [0, 1, 2, 3, 4] have no" in str(w.message)]
    assert len(odd) == 1 and "N m at hover" in odd[0]  # the N = 5 ring
    return {c.name: c.config() for c in suite.cells}


def test_every_cell_is_paper_robust_plus_one_change_and_flyable(cells):
    robust = load_config("paper_robust")
    assert len(cells) >= 10
    for name, cfg in cells.items():
        assert cfg.noise == robust.noise and cfg.initial == robust.initial, name
        assert cfg.attachments.perturbation_radius == 0.05, name
        assert cfg.disturbances.gust_std == 0.0, name  # constant disturbances only
        assert worst_hover_fraction(cfg) < HOVER_LIMIT, name


def test_constant_winds_cover_two_directions_two_magnitudes_and_a_vertical_part(cells):
    winds = np.array([c.disturbances.wind_force for c in cells.values()
                      if any(c.disturbances.wind_force)])
    mags = np.linalg.norm(winds, axis=1)
    assert len({round(m, 6) for m in mags}) >= 2
    assert len({tuple(np.round(w / m, 6)) for w, m in zip(winds, mags, strict=True)}) >= 2
    assert (winds[:, 2] != 0).any()


def test_constant_torque_cell_has_a_fixed_unknown_com_offset(cells):
    dist = cells["com_2cm"].disturbances
    assert (dist.com_offset, dist.com_offset_mode) == (0.02, "circle")


@pytest.mark.filterwarnings("ignore:attachment layout is not centro-symmetric")  # N = 5
@pytest.mark.parametrize("name, n", [("n5_saturated", 5), ("n6_saturated", 6)])
def test_saturated_cells_sit_at_the_smallest_f_max_that_validates(cells, name, n):
    """f_max is the smallest multiple of 0.01 N that the suite's check accepts: found from the
    closed form m g / (4 N HOVER_LIMIT) rounded up, and 0.01 N less is refused."""
    cfg = cells[name]
    assert cfg.attachments.num_quadrotors == n
    smallest = 2.0 * 9.8 / (4 * n * HOVER_LIMIT)
    assert cfg.quadrotor.f_max == pytest.approx(math.ceil(smallest * 100) / 100)
    check_flyable(cfg, name)
    with pytest.raises(ConfigError, match="hover needs"):
        check_flyable(with_overrides(cfg, f_max=round(cfg.quadrotor.f_max - 0.01, 2)), name)


def test_n8_cell_hovers_at_ninety_percent_with_the_same_shape(cells):
    cfg = cells["n8_hover90"]
    assert cfg.attachments.num_quadrotors == 8
    assert worst_hover_fraction(cfg) == pytest.approx(0.9, abs=5e-4)
    np.testing.assert_allclose(np.array(cfg.payload.inertia) / cfg.payload.mass,
                               np.array([0.17, 0.17, 0.34]) / 2.0)


def test_layout_cells_are_drawn_off_the_ring(cells):
    a = {k: cells[k].attachments for k in ("ring_jitter", "ring_spread", "random_layout")}
    assert a["ring_jitter"].angle_jitter > 0 and a["ring_jitter"].layout == "ring"
    assert a["ring_spread"].radius_spread == (0.3, 0.8) and a["ring_spread"].layout == "ring"
    assert a["random_layout"].layout == "random"
    assert a["random_layout"].radius_spread == (0.3, 0.8)
