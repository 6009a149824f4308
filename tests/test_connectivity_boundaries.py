"""The voxel certificate at its boundaries, in exact geometry: a centre at exactly the margin,
cell tests that keep ``EPS`` on their safe side, cells that only several boxes cover together,
the line intervals the cover test solves, and the straight move into the first cell."""

import numpy as np
import pytest

from cotransport_env.planning import connectivity as cn
from cotransport_env.planning import obstacles as ob
from tests.cell_lattice import cell_points

# Exact geometry for the boundary tests: a box filling x >= 1 (y, z inside it), a disc of
# radius 1/4 and a margin of 1/8, so that the disc-to-box distance is d = 1 - x - 1/4 exactly
# (binary fractions) for centres at x < 3/4.
WALL = np.array([[[1.0, -5.0, -5.0], [2.0, 5.0, 5.0]]])
R4, M8 = 0.25, 0.125
AT_MARGIN = 1.0 - R4 - M8  # x where d = margin


def test_free_space_is_the_closed_box_and_strictly_more_than_the_margin():
    """``bounds`` is closed (a centre on its faces is inside) and a centre is free only when
    the disc keeps *more* than ``margin`` (issue 21 mutants: ``<=`` turned into ``<``,
    ``>`` into ``>=``)."""
    bounds = np.array([[0.0, -0.5, -0.5], [AT_MARGIN, 0.5, 0.5]])
    free = cn.FreeSpace(np.zeros((0, 2, 3)), bounds, R4, 0.1, M8)
    corners = np.stack(np.meshgrid(*bounds.T, indexing="ij"), -1).reshape(-1, 3)
    assert free.points(corners).all()
    assert not free.points(bounds[1] + [1e-12, 0, 0]) and not free.points(bounds[0] - 1e-12)
    walled = cn.FreeSpace(WALL, np.array([[0.0, -0.5, -0.5], [0.9, 0.5, 0.5]]), R4, 0.1, M8)
    assert float(ob.disc_clearance(np.array([AT_MARGIN, 0, 0]), WALL, R4, 0.1)) == M8
    assert not walled.points(np.array([AT_MARGIN, 0.0, 0.0]))  # exactly the margin: not free
    assert walled.points(np.array([AT_MARGIN - 1e-12, 0.0, 0.0]))


def test_cell_tests_keep_eps_on_their_safe_side():
    """``margin + EPS`` is the threshold of both cell tests: a cell whose face is free by
    ``2 EPS`` stays possibly free, one whose face is free by only ``EPS / 2`` counts as
    blocked (the claim's tolerance), and a cell whose face is within ``margin`` by half of
    ``EPS`` is not surely free (a point of it is not free), whatever the rounding (issue 21
    mutants: the ``EPS`` signs flipped)."""
    def one_cell(lo):
        free = cn.FreeSpace(WALL, np.array([[lo, -0.05, -0.05], [lo + 0.1, 0.05, 0.05]]), R4,
                            0.1, M8)
        possibly, surely = cn.cell_states(free, cn.Grid.tiling(free.bounds, 0.1))
        assert possibly.shape == (1, 1, 1)
        return free, possibly[0, 0, 0], surely[0, 0, 0]

    # One cell per axis (resolution 0.1): x from a face to 0.1 m nearer the wall.
    free, possibly, surely = one_cell(AT_MARGIN - 2 * cn.EPS)
    assert free.points(np.array([AT_MARGIN - 2 * cn.EPS, 0.0, 0.0]))  # free by 2 EPS
    assert possibly and not surely
    free, possibly, surely = one_cell(AT_MARGIN - 0.5 * cn.EPS)
    assert not possibly and not surely  # free by EPS / 2 only: within the tolerance
    # One cell whose far face reaches the margin by half of EPS.
    hi = AT_MARGIN + 0.5 * cn.EPS
    inner = cn.FreeSpace(WALL, np.array([[hi - 0.1, -0.05, -0.05], [hi, 0.05, 0.05]]), R4, 0.1,
                         M8)
    assert not inner.points(np.array([hi, 0.0, 0.0]))  # truth: that face is not free
    possibly, surely = cn.cell_states(inner, cn.Grid.tiling(inner.bounds, 0.1))
    assert possibly[0, 0, 0] and not surely[0, 0, 0]


def _two_walls(axis, gap):
    """Two boxes filling the half-spaces below and above a plane across ``axis``, whose sets
    ``d <= margin`` (disc R4, thickness 0.1, margin M8) meet at 0 (``gap`` 0) or leave a
    ``gap`` m wide strip about 0 where the disc is free; one 0.2 m cell about the origin."""
    reach = R4 + M8 if axis < 2 else 0.05 + M8
    lo, hi = np.full((2, 3), -5.0), np.full((2, 3), 5.0)
    hi[0, axis], lo[1, axis] = -reach, reach + gap
    boxes = np.stack([lo, hi], axis=1)
    free = cn.FreeSpace(boxes, np.array([[-0.1] * 3, [0.1] * 3]), R4, 0.1, M8)
    return free, cn.Grid.tiling(free.bounds, 0.2)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_two_half_covering_boxes_block_the_cell_together(axis):
    """Issue 30 item 3, by hand: each box covers half of the cell and neither all of it (a
    corner of the cell is free of each), so the single-box test never blocked it; together
    they cover it.  Apart by 4 EPS, the strip between them is free and the cell stays
    possibly free."""
    free, grid = _two_walls(axis, 0.0)
    corner = np.full(3, 0.1)
    for box in free.corners:
        assert np.min(ob.disc_clearance(np.stack([corner, -corner]), box[None], R4, 0.1)) <= M8
        assert np.max(ob.disc_clearance(np.stack([corner, -corner]), box[None], R4, 0.1)) > M8
    possibly, surely = cn.cell_states(free, grid)
    assert grid.shape == (1, 1, 1) and not possibly[0, 0, 0] and not surely[0, 0, 0]
    free, grid = _two_walls(axis, 4 * cn.EPS)
    middle = np.zeros(3)
    middle[axis] = 2 * cn.EPS
    assert free.points(middle)
    possibly, _ = cn.cell_states(free, grid)
    assert possibly[0, 0, 0]


def test_three_boxes_that_cover_a_cell_only_in_parts(monkeypatch):
    """A 0.2 m cell about the origin: one box's set is x <= 0, one's y >= 0, and a third's
    rounded corner (its rectangle's corner at (0.25, -0.25), 0.354 m from the origin) holds
    the quadrant x, y > 0 left over, but no cross-section of the cell along any axis lies in a
    single set: the cell's halves do (``SPLITS``)."""
    big, reach = 5.0, R4 + M8
    boxes = np.array([[[-big, -big, -big], [-reach, big, big]],
                      [[-big, reach, -big], [big, big, big]],
                      [[0.25, -big, -big], [big, -0.25, big]]])
    free = cn.FreeSpace(boxes, np.array([[-0.1] * 3, [0.1] * 3]), R4, 0.1, M8)
    grid = cn.Grid.tiling(free.bounds, 0.2)
    pts = cell_points(grid, 21).reshape(-1, 3)
    assert not free.points(pts).any()  # truth on a lattice
    assert not cn.cell_states(free, grid)[0][0, 0, 0]
    monkeypatch.setattr(cn, "SPLITS", 0)
    assert cn.cell_states(free, grid)[0][0, 0, 0]


def test_line_intervals_are_the_disc_distance_solved():
    """``_line_interval`` against the distance it inverts: at its ends ``d = margin`` (to
    1e-9), inside ``d <= margin``, just outside ``d > margin``, and empty where no point of
    the line comes within ``margin`` (random boxes and lines along each axis)."""
    rng = np.random.default_rng(4)
    margin, half = 0.3, 0.05
    t = np.linspace(-6.0, 6.0, 4001)
    for _ in range(200):
        lo = rng.uniform(-1.0, 1.0, 3)
        box = np.stack([lo, lo + rng.uniform(0.1, 1.5, 3)])
        axis = int(rng.integers(3))
        u, v = rng.uniform(-2.0, 2.0, 2)
        pts = np.zeros((len(t), 3))
        pts[:, axis] = t
        pts[:, [k for k in range(3) if k != axis]] = (u, v)
        d = ob.disc_clearance(pts, box[None], R4, 2 * half)
        a, b = cn._line_interval(box, axis, u, v, R4, half, margin)
        inside = (t >= a) & (t <= b)
        assert np.all(d[inside] <= margin + 1e-9)
        assert np.all(d[~inside] > margin - 1e-2)  # within a step of t near the ends
        if a <= b:
            ends = np.zeros((2, 3))
            ends[:, axis] = (a, b)
            ends[:, [k for k in range(3) if k != axis]] = (u, v)
            np.testing.assert_allclose(ob.disc_clearance(ends, box[None], R4, 2 * half),
                                       margin, atol=1e-9)
        else:
            assert d.min() > margin - 1e-2


def test_cells_within_the_margin_above_a_box_are_not_surely_free():
    """Cells whose vertical gap to a box is less than ``h / 2 + margin`` but more than
    ``h / 2`` plus a cell are visited too, against dense points of every cell (issue 21
    mutant: the vertical reach without the margin)."""
    slab = np.array([[[-5.0, -5.0, -0.8], [5.0, 5.0, -0.7]]])  # z down: the slab below
    bounds = np.array([[-0.2, -0.2, -1.2], [0.2, 0.2, -0.8 - 0.14]])  # gap 0.14 m at most
    free = cn.FreeSpace(slab, bounds, R4, 0.1, M8)
    grid = cn.Grid.tiling(bounds, 0.05)
    _, surely = cn.cell_states(free, grid)
    pts = cell_points(grid)
    ok = free.points(pts.reshape(-1, 3)).reshape(pts.shape[:-1]).all(-1)
    assert not free.points(bounds[1])  # the lowest centres are within the margin
    assert not np.any(surely & ~ok), "a cell with a point within the margin is surely free"
    assert surely.any()  # the top of the box is far enough


def test_start_is_not_joined_to_a_cell_across_a_wall():
    """A start whose only surely free cells within reach lie across a slab spanning the whole
    box: no straight free move reaches them, so the answer is never "connected" (the slab
    leaves no path); issue 21 mutant: the entry move unchecked."""
    slab = np.array([[[-5.0, -5.0, -0.8], [5.0, 5.0, -0.7]]])
    bounds = np.array([[-0.4, -0.4, -1.02], [0.4, 0.4, -0.3]])  # 4 x 4 x 4 cells
    free = cn.FreeSpace(slab, bounds, R4, 0.1, M8)
    start, goal = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, -0.32])
    assert free.points(start) and free.points(goal)
    grid = cn.Grid.tiling(bounds, 0.2)
    _, surely = cn.cell_states(free, grid)
    assert grid.shape == (4, 4, 4) and not surely[..., :3].any() and surely[..., 3].all()
    assert grid.index(start)[2] == 0  # its only surely free cells: 3 cells away, across
    cert = cn.certify(free, start, goal, 0.2)
    assert cert.status == "disconnected"


def test_a_cell_within_eps_beyond_the_margin_is_not_surely_free():
    """The surely free test keeps ``EPS`` on its safe side at the far end of a box's reach
    too: a cell whose nearest face is ``EPS / 2`` beyond the margin (free by less than
    ``EPS``) still counts as touched, so the cells visited per box must reach it (issue 21
    mutant: the last cell of ``Grid.block`` by floor instead of ceil)."""
    wall = np.array([[[-2.0, -5.0, -5.0], [-1.0, 5.0, 5.0]]])  # d = x + 3/4 for x > -3/4
    lo = -1.0 + R4 + M8 + 0.5 * cn.EPS
    free = cn.FreeSpace(wall, np.array([[lo, -0.05, -0.05], [lo + 0.1, 0.05, 0.05]]), R4, 0.1,
                        M8)
    d = float(ob.disc_clearance(np.array([lo, 0.0, 0.0]), wall, R4, 0.1))
    assert M8 < d <= M8 + cn.EPS
    _, surely = cn.cell_states(free, cn.Grid.tiling(free.bounds, 0.1))
    assert surely.shape == (1, 1, 1) and not surely[0, 0, 0]


@pytest.mark.parametrize("axis", [0, 1])
def test_sets_that_touch_exactly_cover_the_cell_by_the_sweep_alone(axis, monkeypatch):
    """Two walls whose sets ``d <= margin + EPS`` meet in exactly one plane, ``x = 0.0`` in
    floating point too (the faces at ``-+sigma``, ``sigma`` as the cover test computes it):
    the second set's interval starts exactly where the first ends, and the sweep goes on
    through it, so the cell is covered without splitting it."""
    import math

    sigma = R4 + math.sqrt((M8 + cn.EPS) * (M8 + cn.EPS))
    lo, hi = np.full((2, 3), -5.0), np.full((2, 3), 5.0)
    hi[0, axis], lo[1, axis] = -sigma, sigma
    free = cn.FreeSpace(np.stack([lo, hi], axis=1), np.array([[-0.1] * 3, [0.1] * 3]), R4,
                        0.1, M8)
    grid = cn.Grid.tiling(free.bounds, 0.2)
    a = cn._line_interval(free.corners[0], axis, 0.05, 0.05, R4, 0.05, M8 + cn.EPS)
    b = cn._line_interval(free.corners[1], axis, 0.05, 0.05, R4, 0.05, M8 + cn.EPS)
    assert a[1] == 0.0 == b[0]
    monkeypatch.setattr(cn, "SPLITS", 0)
    assert not cn.cell_states(free, grid)[0][0, 0, 0]
