"""A scene's static geometry as an occupancy grid (what a lidar-based localizer is given)."""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from crowdmap._validation import positive
from crowdmap.grid import Grid
from crowdmap.sim.scene import Scene


def occupancy_grid(scene: Scene, resolution: float = 0.1) -> tuple[Grid, NDArray[np.bool_]]:
    """Rasterise obstacles and walls (walls as thick as one cell) over the scene's bounds.

    Returns
    -------
    grid : Grid
        Covering ``scene.bounds`` at `resolution` metres.
    occupied : ndarray of bool, shape ``grid.shape``
        True where a cell's centre lies in an obstacle or within half a cell of a wall.
    """
    res = positive(resolution, "resolution")
    grid = Grid.from_extent(scene.bounds, res)
    centers = grid.cell_centers().reshape(-1, 2)
    parts = [o.shape for o in scene.obstacles]
    parts += [shapely.LineString(w).buffer(res / 2) for w in scene.walls]
    if not parts:
        return grid, np.zeros(grid.shape, dtype=bool)
    solid = shapely.union_all(parts)
    inside = shapely.contains_xy(solid, centers[:, 0], centers[:, 1])
    return grid, inside.reshape(grid.shape)
