"""The reproduction's Figs. 8-11: one Fig. 10 course (over, under, around, checked by geometry),
error bands over 20 seeds with peers in a second panel, and snapshots of the assembly."""

import numpy as np
import pytest

from cotransport_env.config import load_config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.planning import obstacles as ob
from cotransport_env.planning import planner as planning
from cotransport_env.planning.worlds import maneuvers_world
from cotransport_env.report import figures
from cotransport_env.rollout import Episodes
from cotransport_env.trajectory import nominal_wrench, waypoint_course
from cotransport_env.trajectory.references import MANEUVERS_DURATIONS, MANEUVERS_WAYPOINTS

CLEARANCE = planning.CLUTTERED_PLAN["clearance"]


def test_band_is_the_mean_and_the_10th_and_90th_order_statistics():
    """With K = 21 episodes, linear interpolation puts the 10th and 90th percentiles exactly on
    the 3rd smallest and 3rd largest value: a closed form of the sorted columns."""
    values = np.random.default_rng(0).lognormal(size=(21, 40))
    b = figures.band(np.arange(40) * 0.01, values, terminated=2)
    ordered = np.sort(values, axis=0)
    np.testing.assert_array_equal(b.low, ordered[2])
    np.testing.assert_array_equal(b.high, ordered[18])
    np.testing.assert_allclose(b.mean, values.sum(0) / 21, rtol=1e-15)
    assert (b.episodes, b.terminated) == (21, 2)
    with pytest.raises(ValueError, match="finite"):
        figures.band(np.arange(40), np.where(values > 3, np.nan, values))


def _episodes(pos, att, steps, terminated, tube):
    K, T = pos.shape
    nan = np.full((K, T), np.nan)
    return Episodes(seeds=np.arange(K), time=0.01 * np.arange(1, T + 1), pos_error=pos,
                    att_error=att, effort=nan, fallbacks=np.zeros((K, T)),
                    fallbacks_known=True, terminated=terminated,
                    reason=np.where(terminated, "collision", ""), steps=steps,
                    returns=np.zeros(K), position=None, reference=None, euler=None,
                    wall_time=0.0, tube_radius=tube)


def test_a_crash_counts_at_the_tube_radius_and_never_narrows_the_band():
    """Episode 1 ends after 3 of 5 steps: its unflown steps count at the tube radius (position)
    and at ``metrics.ATT_ERROR_MAX`` (attitude), so the band's top is those values there."""
    pos = np.full((2, 5), 0.01)
    att = np.full((2, 5), 0.001)
    pos[1, 3:] = att[1, 3:] = np.nan
    ep = _episodes(pos, att, np.array([5, 3]), np.array([False, True]), tube=0.5)
    bands = figures.error_bands(ep)
    np.testing.assert_allclose(bands["pos_error"].mean, [0.01] * 3 + [0.255] * 2)
    np.testing.assert_allclose(bands["pos_error"].high[3:], 0.01 + 0.9 * 0.49)
    np.testing.assert_allclose(bands["att_error"].mean[3:], 0.5005)
    assert bands["pos_error"].terminated == 1


def test_the_course_config_is_the_maneuvers_world_and_its_stored_reference():
    cfg = load_config(figures.COURSE)
    w = maneuvers_world()
    np.testing.assert_array_equal(ob.config_corners(cfg), w["obstacles"])
    assert cfg.reference.name == figures.COURSE == "maneuvers"
    course = waypoint_course(figures.COURSE)
    np.testing.assert_allclose(course.evaluate(course.breaks)[:, :3], MANEUVERS_WAYPOINTS,
                               atol=1e-9)
    np.testing.assert_allclose(MANEUVERS_WAYPOINTS[[0, -1]], [w["start"], w["goal"]])
    assert cfg.sim.max_steps * cfg.sim.control_dt >= course.duration + 2.9


def _course_samples():
    cfg = load_config(figures.COURSE)
    traj = waypoint_course(figures.COURSE)
    t = np.linspace(0.0, traj.duration, 20001)
    b3 = nominal_wrench(traj, t, cfg.payload.mass, np.array(cfg.payload.inertia),
                        cfg.payload.gravity).b3
    return cfg, traj.evaluate(t), b3


def test_the_course_goes_over_under_and_around_by_geometry():
    """At every sample where the disc (radius R) overlaps a box's x-range the reference is
    above the "over" wall's top, below the "under" wall's bottom, and beside the pillar (which
    stands floor to ceiling, so nothing else passes it), each by the planned clearance; the
    straight line from start to goal would touch every box (each manoeuvre is needed); and the
    tilted disc keeps the clearance everywhere (20 001 samples)."""
    cfg, p, b3 = _course_samples()
    w = maneuvers_world()
    R, h = ob.assembly_disc(cfg)
    for (lo, hi), kind in zip(w["obstacles"], w["maneuvers"], strict=True):
        near = (p[:, 0] > lo[0] - R) & (p[:, 0] < hi[0] + R)
        assert near.any()
        if kind == "over":  # altitude -z above the top (-lo z) by half the disc and clearance
            assert np.all(-p[near, 2] - 0.5 * h - CLEARANCE > -lo[2] - 1e-3)
        elif kind == "under":
            assert np.all(-p[near, 2] + 0.5 * h + CLEARANCE < -hi[2] + 1e-3)
        else:
            assert kind == "around" and lo[2] <= -4.0 and hi[2] == 0.0  # floor to ceiling
            inside = (p[near, 1] > lo[1] - R - CLEARANCE) & (p[near, 1] < hi[1] + R + CLEARANCE)
            assert not inside.any()
        line = w["start"] + np.linspace(0, 1, 2001)[:, None] * (w["goal"] - w["start"])
        assert ob.disc_clearance(line, np.array([[lo, hi]]), R, h).min() < CLEARANCE
    clear = ob.disc_clearance(p, w["obstacles"], R, h, axes=b3)
    assert clear.min() >= CLEARANCE - 1e-3


def _captured(monkeypatch):
    figs = {}
    monkeypatch.setattr(figures, "save_figure", lambda fig, path, **kw: figs.setdefault(
        path.name, fig))
    return figs


@pytest.mark.slow
def test_bands_over_20_seeds_with_a_peer_panel(tmp_path, monkeypatch):
    """``course_flights`` with a peer: every band comes from 20 seeds, its mean lies within
    its 10-90 % band at every step, the band is recomputed from the episodes, a peer that is
    the paper's controller again gives the same bands (the injection flies what it is given),
    and Figs. 9 and 11 get a second panel with the peer; Fig. 8 flies the course."""
    seeds = list(range(20))
    flights = figures.course_flights(seeds, 120, {"again": DistributedWrenchController.from_config})
    assert set(flights["nominal"]) == {figures.PAPER}
    for name in ("fig9 5 cm attachment errors", "fig11 paper_robust"):
        rows = flights[name]
        assert set(rows) == {figures.PAPER, "again"}
        for row in rows.values():
            for q, b in row["bands"].items():
                assert b.episodes == 20 and b.mean.shape == (120,)
                assert np.all(b.low <= b.mean) and np.all(b.mean <= b.high)
                values = getattr(row["episodes"], q)
                np.testing.assert_allclose(b.high, np.percentile(values, 90, axis=0))
        for q in ("pos_error", "att_error"):
            np.testing.assert_array_equal(rows["again"]["bands"][q].mean,
                                          rows[figures.PAPER]["bands"][q].mean)
    nominal = flights["nominal"][figures.PAPER]["episodes"]
    course = waypoint_course(figures.COURSE)
    np.testing.assert_allclose(nominal.reference[0], course.evaluate(nominal.time), atol=1e-9)
    figs = _captured(monkeypatch)
    paths = figures.course_figures(flights, tmp_path)
    assert [p.name for p in paths] == ["fig8_tracking.png", "fig9_errors.png",
                                       "fig11_errors.png", "fig10_course.png"]
    for name in ("fig9_errors.png", "fig11_errors.png"):
        axes = figs[name].axes
        assert len(axes) == 4  # (|e_p|, |e_R|) x (paper's controller, peers)
        labels = [line.get_label() for line in axes[1].get_lines()]
        assert labels == ["again: mean, 10-90 % of 20 seeds"]
        assert len(axes[0].collections) == 1  # the band


def test_a_peer_cannot_replace_the_papers_controller():
    with pytest.raises(ValueError, match="peers: the label"):
        figures.course_flights([0], 1, {figures.PAPER: DistributedWrenchController.from_config})


def test_snapshots_are_the_assembly_at_the_asked_times(tmp_path, monkeypatch):
    """The recorder keeps episode 0 at the nearest control steps; the drawn assembly has one
    payload ring and two rotor arms per robot for each snapshot."""
    cfg = load_config(figures.COURSE)
    on_step, shots = figures.snapshot_recorder([0.0, 0.5, 1.0], cfg.sim.control_dt)
    ep, _ = figures.fly_with_clearance(cfg, DistributedWrenchController.from_config(cfg), [0],
                                       110, on_step)
    assert [s.time for s in shots] == pytest.approx([0.01, 0.5, 1.0])
    np.testing.assert_allclose(shots[2].position, ep.position[0, 99])
    N = cfg.attachments.num_quadrotors
    assert shots[0].attach.shape == (N, 3)
    np.testing.assert_allclose(np.linalg.norm(shots[0].attach, axis=1),
                               cfg.attachments.radius, atol=1e-12)
    figs = _captured(monkeypatch)
    course = waypoint_course(figures.COURSE)
    figures.plot_course(ob.config_corners(cfg), course.evaluate(np.linspace(0, 5, 50)),
                        {"flown": ep.position}, shots, cfg.quadrotor.rotor_layout,
                        cfg.quadrotor.moment_arm, tmp_path / "c.png", "t")
    ax = figs["c.png"].axes[0]
    assert len(ax.get_lines()) == 2 + len(shots) * (1 + 2 * N)


@pytest.mark.slow
def test_the_course_is_flown_without_collision_over_20_seeds():
    flights = figures.course_flights(list(range(20)), None, {})
    for name in ("nominal", "fig11 paper_robust"):
        row = flights[name][figures.PAPER]
        assert row["collision_free"] == 20 and row["min_clearance_m"] > 0, name


@pytest.mark.slow
def test_the_stored_course_is_what_the_planner_gives():
    res = planning.maneuvers_course()
    assert res.success, res.message
    tr = res.trajectory
    np.testing.assert_allclose(tr.evaluate(tr.breaks)[:, :3], MANEUVERS_WAYPOINTS, atol=1e-6)
    np.testing.assert_allclose(tr.durations, MANEUVERS_DURATIONS, atol=1e-6)


def test_train_reproduce_hands_in_the_tuned_integral_and_the_shipped_residual():
    """The peers of the second panel are what the README says: the integral controller with the
    gains of cotransport_env/data/configs/baselines/integral_tuned.yaml (not the defaults) and the
    residual of cotransport_env/data/models/residual_teacher.npz, each built for the scenario it is
    given."""
    from baselines import IntegralWrenchController
    from baselines.integral import IntegralGains
    from baselines.residual import ResidualPolicy
    from train import reproduce
    from train.tune_integral import load_gains

    cfg = load_config(figures.COURSE)
    made = {label: factory(cfg) for label, factory in reproduce.peers().items()}
    assert set(made) == {reproduce.TUNED, reproduce.RESIDUAL}
    tuned = made[reproduce.TUNED]
    assert isinstance(tuned, IntegralWrenchController)
    assert tuned.integral == load_gains() != IntegralGains()
    assert tuned.dt == cfg.sim.control_dt
    assert isinstance(made[reproduce.RESIDUAL], ResidualPolicy)
    shipped = reproduce.DEFAULT_MODEL
    assert shipped.name == "residual_teacher.npz" and shipped.is_file()
