"""Layouts drawn per episode (angle_jitter, radius_spread, layout "random"), the fixed-magnitude
centre-of-mass offset, and the load-time warning where the paper's controller cannot fly a
layout (Assumption 1), with its static torque imbalance."""

import warnings

import numpy as np
import pytest

from cotransport_env.config import ConfigError, load_config
from cotransport_env.envs.checks import check_layout
from cotransport_env.physics.geometry import object_mixing, perturb_layout, ring_layout
from cotransport_env.physics.state import assembly_mixing
from cotransport_env.planning.obstacles import assembly_disc
from cotransport_env.sim import layouts
from cotransport_env.sim.layouts import draw_attachments
from cotransport_env.sim.simulator import TransportSim
from cotransport_env.trajectory.feasibility import Robot, hover_imbalance, min_hover_fraction

JITTER = {"attachments.angle_jitter": 0.3}
SPREAD = {"attachments.radius_spread": [0.3, 0.8]}
RANDOM = {"attachments.layout": "random", "attachments.radius_spread": [0.3, 0.8]}


def _draws(overrides, count, seed=0, base="paper_8quad"):
    cfg = load_config(base, **overrides)
    rng = np.random.default_rng(seed)
    d, alpha = zip(*(draw_attachments(cfg, rng) for _ in range(count)), strict=True)
    return cfg, np.stack(d), np.stack(alpha)


@pytest.mark.parametrize("overrides", [JITTER, SPREAD, RANDOM], ids=["jitter", "spread", "random"])
def test_drawn_layouts_are_seeded(overrides):
    _, d1, a1 = _draws(overrides, 5, seed=7, base="paper_robust")
    _, d2, a2 = _draws(overrides, 5, seed=7, base="paper_robust")
    _, d3, _ = _draws(overrides, 5, seed=8, base="paper_robust")
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(a1, a2)
    assert not np.allclose(d1, d3)


def test_jitter_moves_only_the_angles_within_the_bound():
    cfg, d, alpha = _draws(JITTER, 200)
    d0, a0 = ring_layout(8, 0.5)
    np.testing.assert_array_equal(d, np.broadcast_to(d0, d.shape))
    shift = np.angle(np.exp(1j * (alpha - a0)))
    assert np.abs(shift).max() <= 0.3 and np.abs(shift).max() > 0.29  # bounded, and used
    assert np.all((alpha >= -np.pi) & (alpha < np.pi))


def test_spread_draws_every_radius_in_range_on_the_ring_angles():
    _, d, alpha = _draws(SPREAD, 200)
    assert d.min() >= 0.3 and d.max() <= 0.8
    assert d.min() < 0.31 and d.max() > 0.79  # the whole range, not a point of it
    np.testing.assert_allclose(alpha, np.broadcast_to(ring_layout(8, 0.5)[1], alpha.shape))


def test_random_layouts_are_off_centre_and_can_hover():
    cfg, d, alpha = _draws(RANDOM, 40)
    assert d.min() >= 0.3 and d.max() <= 0.8
    centroid = np.hypot((d * np.cos(alpha)).mean(1), (d * np.sin(alpha)).mean(1))
    assert centroid.min() > 1e-3 and np.median(centroid) > 0.05
    q = cfg.quadrotor
    for di, ai in zip(d, alpha, strict=True):
        fleet = Robot(di, ai, q.moment_arm, q.yaw_coefficient, q.f_max, q.rotor_layout)
        assert min_hover_fraction(19.6, fleet) <= cfg.attachments.random_hover_limit


def test_a_random_layout_that_never_hovers_is_refused(monkeypatch):
    monkeypatch.setattr(layouts, "MAX_LAYOUT_DRAWS", 3)
    cfg = load_config("paper_8quad", **RANDOM, **{"attachments.random_hover_limit": 0.5})
    with pytest.raises(ValueError, match="random_hover_limit = 0.5"):
        draw_attachments(cfg, np.random.default_rng(0))  # the uniform hover alone needs 68 %


def test_existing_scenarios_draw_as_before():
    """Only configured draws are made: paper_robust's layout is the 5 cm perturbation of the
    ring, drawn first from the episode's generator, as before the new options."""
    cfg = load_config("paper_robust")
    d, alpha = draw_attachments(cfg, np.random.default_rng(3))
    d0, a0 = perturb_layout(*ring_layout(8, 0.5), 0.05, np.random.default_rng(3))
    np.testing.assert_array_equal(d, d0)
    np.testing.assert_array_equal(alpha, a0)


def _com(sim):
    """The true centre-of-mass offsets (B, 2), m, read back from the mixing (dynamics eq.)."""
    q = sim.cfg.quadrotor
    G = object_mixing(sim.data.d, sim.data.alpha, q.rotor_layout, q.moment_arm,
                      q.yaw_coefficient)
    extra = sim.data.mixing - G  # rows 1, 2: (c_y, -c_x) times the thrust row
    return np.stack([-extra[:, 0, 2, 0] / G[:, 0, 0, 0], extra[:, 0, 1, 0] / G[:, 0, 0, 0]], -1)


def test_com_offset_circle_has_the_fixed_magnitude_and_leaves_the_other_draws():
    sims = {}
    for mode in ("disc", "circle"):
        cfg = load_config("paper_robust", **{"disturbances.com_offset": 0.02,
                                             "disturbances.com_offset_mode": mode})
        sims[mode] = TransportSim(cfg, 64)
        sims[mode].reset([np.random.default_rng(s) for s in range(64)])
    r = {m: np.linalg.norm(_com(s), axis=-1) for m, s in sims.items()}
    np.testing.assert_allclose(r["circle"], 0.02, rtol=1e-9)
    assert r["disc"].max() <= 0.02 and r["disc"].min() < 0.01
    c, dsc = _com(sims["circle"]), _com(sims["disc"])  # same directions, other radii
    np.testing.assert_allclose(c / r["circle"][:, None], dsc / r["disc"][:, None], atol=1e-9)
    np.testing.assert_array_equal(sims["circle"].data.x, sims["disc"].data.x)
    # the mixing read back is the dynamics' own: assembly_mixing with that offset
    q = sims["circle"].cfg.quadrotor
    np.testing.assert_allclose(assembly_mixing(sims["circle"].data.d, sims["circle"].data.alpha,
                                               q.rotor_layout, q.moment_arm, q.yaw_coefficient,
                                               c), sims["circle"].data.mixing, atol=1e-12)


@pytest.mark.parametrize("overrides, message", [
    ({"attachments.radius_spread": [0.3]}, "attachments.radius_spread"),
    ({"attachments.radius_spread": [0.8, 0.3]}, "0 <= min <= max"),
    ({"attachments.radius_spread": [0.0, 0.0]}, "max > 0"),
    ({"attachments.layout": "random"}, "required with layout 'random'"),
    ({"attachments": [(0.5, 0.0), (0.5, np.pi)], "attachments.radius_spread": [0.3, 0.8]},
     "with layout 'explicit'"),
    ({**RANDOM, "attachments.angle_jitter": 0.1}, "0 with layout 'random'"),
    ({"attachments.angle_jitter": 3.2}, r"\[0, pi\] rad"),
    ({"attachments.angle_jitter": -0.1}, "attachments.angle_jitter"),
    ({"attachments.layout": "grid"}, "'ring' or 'explicit' or 'random'"),
    ({**RANDOM, "attachments.random_hover_limit": 0.0}, "attachments.random_hover_limit"),
    ({**RANDOM, "attachments.random_hover_limit": 1.01}, r"\(0, 1\]"),
    ({"disturbances.com_offset_mode": "ring"}, "disturbances.com_offset_mode"),
])
def test_bad_layout_options_name_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config("paper_8quad", **overrides)


def test_boundary_values_are_allowed():
    load_config("paper_8quad", **{"attachments.angle_jitter": float(np.pi)})
    load_config("paper_8quad", **{"attachments.radius_spread": [0.0, 0.5]})
    load_config("paper_8quad", **RANDOM, **{"attachments.random_hover_limit": 1.0})


def test_hover_imbalance_by_hand():
    """Two robots at (0.5, 0) and (0.3, pi) m carrying 0.5 kg: each allocates half of the
    4.9 N, and their rotors' pitch torques (-p* about each control y axis, the same p* since the
    "x" rotors look alike from both sides) cancel, so what is left is the thrusts' torque
    about the centre: tau_y = 2.45 N * (0.5 m - 0.3 m) = 0.49 N m (p x (-F e3) = F (-y, x, 0))."""
    fleet = Robot(np.array([0.5, 0.3]), np.array([0.0, np.pi]))
    np.testing.assert_allclose(hover_imbalance(4.9, fleet), [0.0, 0.49, 0.0], atol=1e-9)
    cfg = load_config("paper_8quad", attachments=[(0.5, 0.0), (0.3, np.pi)], mass=0.5)
    with pytest.warns(UserWarning, match=r"robots \[0, 1\].*0\.490 N m at hover.*0\.000, 0\.490"):
        check_layout(cfg)


def test_centro_symmetric_layouts_balance_and_do_not_warn():
    d, alpha = ring_layout(8, 0.5, phase=0.2)
    np.testing.assert_allclose(hover_imbalance(19.6, Robot(d, alpha)), 0.0, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_layout(load_config("paper_robust"))  # the perturbation alone does not warn


@pytest.mark.parametrize("overrides", [JITTER, SPREAD, RANDOM], ids=["jitter", "spread", "random"])
def test_drawn_layouts_warn_with_their_imbalance(overrides):
    cfg = load_config("paper_robust", **overrides)
    with pytest.warns(UserWarning, match=r"drawn per episode.*median \d+\.\d+ N m, largest"):
        check_layout(cfg)


def test_min_hover_fraction_closed_forms():
    d, alpha = ring_layout(8, 0.5)
    # the 32 rotors at equal thrust balance and the mean is a lower bound: m g / (4 N f_max)
    assert min_hover_fraction(19.6, Robot(d, alpha)) == pytest.approx(19.6 / (32 * 0.9))
    one_side = Robot(np.full(3, 0.5), np.array([-0.2, 0.0, 0.2]))  # rotors all at x > 0.2 m
    assert min_hover_fraction(19.6, one_side) == np.inf


@pytest.mark.parametrize("overrides", [SPREAD, RANDOM], ids=["spread", "random"])
def test_collision_disc_holds_the_largest_drawn_radius(overrides):
    cfg = load_config("paper_robust", **overrides)
    radius, _ = assembly_disc(cfg)
    assert radius == pytest.approx(0.8 + 0.05 + 0.1414 * np.sqrt(2))
