"""A lattice of points in every cell of a grid: the dense truth that the connectivity tests
check cell states against."""

import numpy as np

from cotransport_env.planning import connectivity as cn


def cell_points(grid: cn.Grid, n: int = 5) -> np.ndarray:
    """An n^3 lattice in every cell, corners included: (nx, ny, nz, n^3, 3), m."""
    u = np.linspace(0, 1, n)
    offs = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in grid.shape], indexing="ij"), -1)
    return grid.lo + (idx[..., None, :] + offs) * grid.cell
