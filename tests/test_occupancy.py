"""The static map: walls rasterised so that no free path crosses them."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
import shapely
from crowdmap.grid import Grid
from crowdmap.planning.costmap import Costmap
from crowdmap.planning.planners import make_planner
from crowdmap.sim.occupancy import occupancy_grid, rasterize_segments
from crowdmap.sim.scene import builtin_scenes, load_scene
from hypothesis import given, settings
from hypothesis import strategies as st

# The 8 neighbour offsets, each unordered pair once.
_HALF_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))


def _crossings(grid: Grid, occupied: np.ndarray, segments: np.ndarray) -> int:
    """Pairs of free 8-neighbours whose centre-to-centre segment meets a wall."""
    walls = shapely.MultiLineString([s for s in segments])
    centers = grid.cell_centers()
    rows, cols = grid.shape
    count = 0
    for dr, dc in _HALF_NEIGHBOURS:
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = centers[r0:r1, c0:c1].reshape(-1, 2)
        b = centers[r0 + dr : r1 + dr, c0 + dc : c1 + dc].reshape(-1, 2)
        free = (
            ~occupied[r0:r1, c0:c1].ravel()
            & ~occupied[r0 + dr : r1 + dr, c0 + dc : c1 + dc].ravel()
        )
        if not free.any():
            continue
        links = shapely.linestrings(np.stack((a[free], b[free]), axis=1))
        count += int(shapely.intersects(links, walls).sum())
    return count


def _touched(grid: Grid, segments: np.ndarray) -> np.ndarray:
    """Cells whose closed square meets a segment, by shapely (the reference)."""
    x0, y0 = grid.origin
    rows, cols = grid.shape
    res = grid.resolution
    c, r = np.meshgrid(np.arange(cols), np.arange(rows))
    boxes = shapely.box(x0 + c * res, y0 + r * res, x0 + (c + 1) * res, y0 + (r + 1) * res)
    walls = shapely.MultiLineString([s for s in segments])
    return shapely.intersects(boxes, walls)


coordinate = st.floats(0.0, 6.0, allow_nan=False)
segment = st.tuples(coordinate, coordinate, coordinate, coordinate).filter(
    lambda s: np.hypot(s[2] - s[0], s[3] - s[1]) > 1e-3
)


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(
    walls=st.lists(segment, min_size=1, max_size=4),
    resolution=st.sampled_from([0.05, 0.1, 0.25, 0.3, 0.5, 1.0]) | st.floats(0.07, 1.3),
    offset=st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7)),
    snap=st.booleans(),
)
def test_no_free_8_connected_step_crosses_a_wall(walls, resolution, offset, snap):
    segs = np.array(walls, dtype=np.float64).reshape(-1, 2, 2)
    if snap:  # walls on grid lines and half-cell lines: the cases rounding used to decide
        segs = np.round(segs / (resolution / 2)) * (resolution / 2) + np.array(offset)
        segs = segs[np.hypot(*(segs[:, 1] - segs[:, 0]).T) > 1e-3]
        if not len(segs):
            return
    origin = (-1.0 + offset[0], -1.0 + offset[1])
    size = 8.0
    n = int(np.ceil(size / resolution))
    grid = Grid(origin, resolution, (n, n))
    occupied = rasterize_segments(grid, segs)
    assert _crossings(grid, occupied, segs) == 0
    # every cell a wall passes through or touches is occupied
    assert not np.any(_touched(grid, segs) & ~occupied)


def test_a_wall_on_a_grid_line_is_kept():
    # y = 2.0 lies exactly half a 0.1 m cell from the centres of rows 19 and 20: the old
    # centre-in-buffer test dropped such a wall or kept it by rounding. It touches both.
    grid = Grid((0.0, 0.0), 0.1, (40, 40))
    segs = np.array([[[0.0, 2.0], [4.0, 2.0]]])
    occupied = rasterize_segments(grid, segs)
    assert occupied[19].all() and occupied[20].all() and occupied.sum() == 80
    assert _crossings(grid, occupied, segs) == 0
    # through the middle of a row, it occupies that row alone
    occupied = rasterize_segments(grid, np.array([[[0.0, 1.95], [4.0, 1.95]]]))
    assert occupied[19].all() and occupied.sum() == 40


@pytest.mark.slow
@pytest.mark.parametrize("name", builtin_scenes())
def test_builtin_scenes_have_every_wall_in_the_static_map(name):
    scene = load_scene(name)
    grid, occupied = occupancy_grid(scene)
    segs = np.array([s for w in scene.walls for s in pairwise(w)])
    if not len(segs):
        pytest.skip(f"{name} has no walls")
    assert np.all(occupied[_touched(grid, segs)])
    assert _crossings(grid, occupied, segs) == 0


def test_an_obstacle_fills_its_cells():
    scene = load_scene("fountain")
    grid, occupied = occupancy_grid(scene)
    centers = grid.cell_centers().reshape(-1, 2)
    for o in scene.obstacles:
        inside = shapely.contains_xy(o.shape, centers[:, 0], centers[:, 1]).reshape(grid.shape)
        assert occupied[inside].all(), o.name


def test_a_shortest_path_in_the_conference_goes_around_its_walls():
    # This plan used to run straight through two walls, 80 m along y = 28.
    scene = load_scene("conference")
    occupancy = occupancy_grid(scene)
    grid = Grid.from_extent(scene.bounds, 0.5)
    costmap = Costmap.build(grid, occupancy, inflation=0.3)
    plan = make_planner("astar-shortest", costmap).plan((10.0, 28.0), (90.0, 28.0))
    assert plan.found
    walls = shapely.MultiLineString([w for w in scene.walls])
    assert not shapely.LineString(plan.xy).intersects(walls)
    assert plan.length > 80.5
