"""The voxel certificate against brute force: dense point checks of every cell, SciPy's flood
fill of the same cells, a flood fill of a fine lattice of free points on small worlds, slots of
known slack, and the free centres across each wall of a random world."""

import numpy as np
import pytest
from scipy import ndimage

from cotransport_env.planning import connectivity as cn
from cotransport_env.planning import grid_search, worlds
from cotransport_env.planning import obstacles as ob
from cotransport_env.planning import planner as planning
from tests.cell_lattice import cell_points

R, H, MARGIN = 0.3, 0.1, 0.1
BOUNDS = np.array([[0.0, 0.0, -1.2], [3.0, 2.0, -0.2]])


def small_world(rng: np.random.Generator, k: int, wall: bool = False) -> cn.FreeSpace:
    """``k`` random boxes; with ``wall``, also a wall across x = 1.5 m with a hole that the
    disc may or may not fit through (it needs half-widths 0.4 m across, 0.15 m vertically)."""
    lo = rng.uniform(BOUNDS[0] - 0.3, BOUNDS[1], (k, 3))
    boxes = np.stack([lo, lo + rng.uniform([0.1, 0.1, 0.1], [1.0, 1.5, 1.0], (k, 3))], axis=1)
    if wall:
        (y0, y1), (z0, z1) = 1.0 + np.array([-1, 1]) * rng.uniform(0.3, 0.5), -0.7 + np.array(
            [-1, 1]) * rng.uniform(0.1, 0.2)
        x0, x1 = 1.4, 1.6
        hole = [[[x0, -1, -2], [x1, y0, 1]], [[x0, y1, -2], [x1, 3, 1]],
                [[x0, y0, -2], [x1, y1, z0]], [[x0, y0, z1], [x1, y1, 1]]]
        boxes = np.concatenate([boxes, np.array(hole, float)])
    return cn.FreeSpace(boxes, BOUNDS, R, H, MARGIN)


@pytest.mark.parametrize("seed", range(6))
def test_cell_states_against_dense_points(seed):
    """Blocked cells have no free point, surely free cells no blocked one; and the surely free
    test is exact: a cell it rejects has a point within margin (to the lattice's spacing)."""
    free = small_world(np.random.default_rng(seed), 4)
    grid = cn.Grid.tiling(BOUNDS, 0.15)
    possibly, surely = cn.cell_states(free, grid)
    pts = cell_points(grid)
    clear = ob.disc_clearance(pts, free.corners, R, H)
    is_free = clear > MARGIN
    assert not np.any(is_free[~possibly])
    assert np.all(is_free[surely])
    spacing = float(np.linalg.norm(grid.cell)) / 4 / 2  # half a lattice diagonal
    assert np.all(clear.min(-1)[~surely] <= MARGIN + spacing)
    blocked_by_one = np.zeros(grid.shape, bool)  # the blocked test is exact box by box
    for box in free.corners:
        blocked_by_one |= np.all(ob.disc_clearance(pts, box[None], R, H) <= MARGIN, axis=-1)
    assert np.all(~possibly[blocked_by_one])  # and the union blocks more, never a free point
    assert 0 < possibly.sum() < possibly.size and 0 < surely.sum()


@pytest.mark.parametrize("seed", range(4))
def test_breadth_first_search_against_scipy_labels(seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((13, 9, 7)) < 0.55
    cells = np.argwhere(mask)
    for diagonal, structure in ((False, ndimage.generate_binary_structure(3, 1)),
                                (True, np.ones((3, 3, 3)))):
        labels, _ = ndimage.label(mask, structure)
        for _ in range(20):
            a, b = (tuple(int(v) for v in cells[rng.integers(len(cells))]) for _ in range(2))
            path = grid_search.cell_path(mask, a, b, diagonal)
            assert (path is not None) == (labels[a] == labels[b])
            assert grid_search.connected(mask, a, b, diagonal) == (labels[a] == labels[b])
            if path is not None:
                assert tuple(path[0]) == a and tuple(path[-1]) == b
                assert np.all(mask[tuple(path.T)])
                steps = np.abs(np.diff(path, axis=0))
                assert np.all(steps.max(1) == 1) and (diagonal or np.all(steps.sum(1) == 1))
    assert grid_search.cell_path(mask, (0, 0, 0), (0, 0, 0), False) is None or mask[0, 0, 0]


@pytest.mark.parametrize("density", [0.3, 0.45, 0.6, 0.75])
def test_goal_directed_search_against_scipy_labels(density):
    """The search that only answers whether a chain exists, on grids large and sparse enough
    for its preference of moves towards the goal to lead it into dead ends and around walls."""
    rng = np.random.default_rng(int(100 * density))
    mask = rng.random((40, 30, 20)) < density
    mask[20, :, :] = False
    mask[20, rng.integers(30), rng.integers(20)] = density > 0.5  # one hole in a wall, or none
    cells = np.argwhere(mask)
    for diagonal, structure in ((False, ndimage.generate_binary_structure(3, 1)),
                                (True, np.ones((3, 3, 3)))):
        labels, _ = ndimage.label(mask, structure)
        for _ in range(30):
            a, b = (tuple(int(v) for v in cells[rng.integers(len(cells))]) for _ in range(2))
            assert grid_search.connected(mask, a, b, diagonal) == (labels[a] == labels[b])
    assert not grid_search.connected(mask, (0, 0, 0), (0, 0, 0), False) or mask[0, 0, 0]


def lattice_connected(free: cn.FreeSpace, start: np.ndarray, goal: np.ndarray,
                      spacing: float) -> bool:
    """Brute force: flood fill (26 neighbours) of the free points of a fine lattice, start and
    goal joined to their nearest lattice points."""
    axes = [np.arange(lo, hi + 1e-9, spacing) for lo, hi in zip(*BOUNDS, strict=True)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    ok = free.points(pts)
    labels, _ = ndimage.label(ok, np.ones((3, 3, 3)))
    a, b = (tuple(np.round((p - BOUNDS[0]) / spacing).astype(int)) for p in (start, goal))
    return bool(ok[a] and ok[b] and labels[a] == labels[b])


def test_certificate_against_a_brute_force_flood_fill():
    """Random small worlds: "disconnected" never where the fine lattice connects, "connected"
    only with a free voxel path (checked every 5 mm); most worlds decided at 5 cm."""
    rng = np.random.default_rng(7)
    start, goal = np.array([0.1, 0.1, -0.3]), np.array([2.9, 1.9, -1.1])
    outcomes = []
    for i in range(40):
        free = small_world(rng, 3, wall=i % 2 == 1)
        if not (free.points(start) and free.points(goal)):
            continue
        cert = cn.connectivity(free, start, goal, (0.2, 0.1, 0.05))
        truth = lattice_connected(free, start, goal, 0.02)
        outcomes.append((cert.status, truth))
        if cert.status == "disconnected":
            assert not truth
        if cert.status == "connected":
            assert truth
            p = cert.path
            n = int(np.ceil(np.linalg.norm(np.diff(p, axis=0), axis=1).max() / 0.005)) + 1
            s = np.linspace(0, 1, n)[:, None, None]
            assert np.all(free.points(p[:-1] + s * (p[1:] - p[:-1])))
    status = [o[0] for o in outcomes]
    assert len(outcomes) >= 15 and status.count("undecided") <= len(outcomes) // 5
    assert "connected" in status and "disconnected" in status


@pytest.mark.parametrize("slack", [0.06, -0.06])
def test_a_slot_of_known_slack_is_decided_at_a_quarter_of_its_slack(slack):
    """A floor-to-ceiling slot 6 cm wider (narrower) than the disc needs: connected
    (disconnected) by 2.5 cm."""
    w = worlds.random_world(0)
    w["obstacles"] = np.array(worlds._wall(np.random.default_rng(1), 5.0, "slot", slack,
                                           0.7, 0.1, 0.25))
    free = cn.FreeSpace(w["obstacles"], w["bounds"], 0.7, 0.1, 0.25)
    cert = cn.connectivity(free, w["start"], w["goal"], (0.2, 0.1, 0.05, 0.025))
    assert cert.status == ("connected" if slack > 0 else "disconnected")
    assert slack < 0 or cert.resolution < 0.1  # 20 cm cells cannot fit in a 6 cm passage


@pytest.mark.parametrize("slack", [0.0, -0.02])
def test_a_slot_with_no_slack_is_decided(slack):
    """Issue 30: the 1.90 m slot (exactly the disc's 1.4 m plus twice the 0.25 m margin) was
    "none found within budget" after 30 s; each cell in it is covered only by both sides.  Its
    free centres are a plane where ``d = margin`` exactly, not free: "no path exists", as for
    the slot 2 cm narrower."""
    w = worlds.random_world(0)
    w["obstacles"] = np.array(worlds._wall(np.random.default_rng(1), 5.0, "slot", slack,
                                           0.7, 0.1, 0.25))
    free = cn.FreeSpace(w["obstacles"], w["bounds"], 0.7, 0.1, 0.25)
    cert = cn.connectivity(free, w["start"], w["goal"])
    assert cert.status == "disconnected"
    res = planning.plan_path(w["start"], w["goal"], w["obstacles"], bounds=w["bounds"])
    assert res.status == "no path exists" and res.message.startswith("no path exists")


def _walls(world):
    """``(x0, x1)`` of each wall of a ``random_world``, in the order of its ``kinds``: the x
    ranges of the boxes that are not pillars (a pillar is at most 0.8 m wide in y)."""
    boxes = world["obstacles"]
    wall = boxes[(boxes[:, 1, 1] - boxes[:, 0, 1]) > 0.8 + 1e-9]
    return sorted({(float(b[0, 0]), float(b[1, 0])) for b in wall})


@pytest.mark.parametrize("seed", range(12))
def test_random_world_passages_have_their_stated_slack(seed):
    """Brute force in the plane through the middle of each wall: the free centres (disc
    radius R, thickness h, margin m) span ``slack`` along the passage's tight axis (y for a
    slot, z otherwise) to the grid step, and a blocked world's closed wall has none (issue 21
    mutants: the vertical margin left out, the blocked wall's slack not negated)."""
    R, h, m = 0.7, 0.1, 0.25
    w = worlds.random_world(seed)
    walls = _walls(w)
    assert len(walls) == len(w["kinds"]) == len(w["slack"])
    free = cn.FreeSpace(w["obstacles"], w["bounds"], R, h, m)
    step = 0.01
    y = np.arange(-worlds.HALL_Y, worlds.HALL_Y + 1e-9, step)
    z = np.arange(worlds.HALL_Z[0], worlds.HALL_Z[1] + 1e-9, step)
    Y, Z = np.meshgrid(y, z, indexing="ij")
    closed = 0
    for (x0, x1), kind, slack in zip(walls, w["kinds"], w["slack"], strict=True):
        pts = np.stack([np.full(Y.shape, 0.5 * (x0 + x1)), Y, Z], -1)
        ok = free.points(pts.reshape(-1, 3)).reshape(Y.shape)
        if kind == "solid" or slack < 0:
            closed += 1
            assert not ok.any(), (kind, slack)
            continue
        along = Y[ok] if kind == "slot" else Z[ok]
        extent = float(along.max() - along.min())
        assert slack - 2 * step - 1e-9 <= extent <= slack + 1e-9, (kind, slack, extent)
    assert closed == int(w["blocked"])


def test_grid_index_holds_the_point_on_every_face():
    """``Grid.index`` names a cell whose closed box holds the point, for points strewn through
    the bounds and on their lower and upper faces (where ``floor`` gives ``shape``, one past
    the last cell); points outside are clipped onto the nearest cell."""
    grid = cn.Grid.tiling(BOUNDS, 0.13)
    rng = np.random.default_rng(0)
    inside = rng.uniform(BOUNDS[0], BOUNDS[1], (300, 3))
    faces = np.repeat(inside[:60], 2, axis=0)
    for k, p in enumerate(faces):
        p[k % 3] = BOUNDS[(k // 3) % 2, k % 3]
    corners = np.stack(np.meshgrid(*BOUNDS.T, indexing="ij"), -1).reshape(-1, 3)
    for p in np.concatenate([inside, faces, corners]):
        idx = np.array(grid.index(p))
        assert np.all((idx >= 0) & (idx < grid.shape)), (p, idx)
        lo = grid.lo + idx * grid.cell
        assert np.all((lo - 1e-12 <= p) & (p <= lo + grid.cell + 1e-12)), (p, idx)
    assert grid.index(BOUNDS[1]) == tuple(s - 1 for s in grid.shape)
    assert grid.index(BOUNDS[1] + 5.0) == tuple(s - 1 for s in grid.shape)
    assert grid.index(BOUNDS[0] - 5.0) == (0, 0, 0)
