"""The three planners of the paper's Table 2, behind one interface.

A planner sees a costmap, a start and a goal, nothing else (nav2's planner seam). Every
planner offers the same two calls: ``plan(start, goal)`` and, at the replanning rate,
``update(pose, live)``, which returns a new `Plan` when the planner wants the robot to
take one and None to keep the current path:

- ``astar-shortest`` (`AStarPlanner` with ``flow=False``): A* on distance, static layer only;
- ``astar-social`` (`AStarPlanner` with ``flow=True``): A* on the crowd-flow costs, once;
- ``crowdplanner`` (`CrowdPlanner`): D* Lite on the crowd-flow costs, repaired at each
  update as the robot moves and its live layer changes. A repaired path replaces the
  current one only when it is cheaper, under the new costs, than what is left of the
  current one by more than ``replan_margin`` (replan hysteresis: a path that flickers
  between two near-equal routes makes the robot weave), or when the current one is
  blocked.

The costmap is never changed by a planner; the live layer is an argument.

Start and goal must be on the map and outside the inflated static layer; with
``snap=True`` a point off the map moves to the map's edge and a blocked one to the nearest
free cell instead, and the `Plan` says so.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap.errors import InputError
from crowdmap.planning.costmap import OFFSETS, Costmap, LiveFlow
from crowdmap.planning.search import DStarLite, shortest_path

PLANNERS = ("astar-shortest", "astar-social", "crowdplanner")


@dataclass(frozen=True)
class Plan:
    """A planned path.

    Attributes
    ----------
    cells : (N, 2) int64
        (row, col) from the start cell to the goal cell; empty when no path was found.
    xy : (N, 2)
        Waypoints, world frame, m: the start point, the centres of the cells between and
        the goal point (a snapped start or goal is its cell's centre), so a robot that
        follows the path ends on the goal, not on its cell's centre (up to half a cell's
        diagonal away).
    cost
        Total move cost under the planner's costs (inf when no path).
    length
        Path length through the waypoints, m.
    snapped
        Notes on a start or goal moved to the nearest free cell (``snap=True``).
    """

    cells: NDArray[np.int64]
    xy: NDArray[np.float64]
    cost: float
    length: float
    snapped: tuple[str, ...] = field(default=())

    @property
    def found(self) -> bool:
        """Whether a path exists."""
        return len(self.cells) > 0

    def as_dict(self) -> dict[str, object]:
        """JSON form: path (world, m), cost, length, found and snap notes."""
        return {
            "found": self.found,
            "cost": self.cost if self.found else None,
            "length": self.length if self.found else None,
            "path": np.round(self.xy, 3).tolist(),
            "snapped": list(self.snapped),
        }


class GridPlanner(ABC):
    """Common part of the planners: resolving start and goal cells, building `Plan`s.

    Parameters
    ----------
    costmap
        The layers to plan on.
    snap
        Move a start or goal that is off the map to its edge, and one that is blocked to
        the nearest free cell, instead of failing.
    """

    name = "grid"

    def __init__(self, costmap: Costmap, snap: bool = False) -> None:
        self.costmap = costmap
        self.snap = snap
        self._goal: tuple[int, int] | None = None

    @abstractmethod
    def plan(self, start: ArrayLike, goal: ArrayLike) -> Plan:
        """Plan from world point `start` to world point `goal` (m); each may be a pose
        (x, y, theta), whose heading is ignored."""

    def update(self, pose: ArrayLike, live: LiveFlow | None = None) -> Plan | None:
        """Called at the replanning rate with the robot's pose (x, y[, theta]), world
        frame, and its live layer; returns a plan to take instead of the current one, or
        None to keep it (a planner that plans once always returns None)."""
        return None

    def _resolve(
        self, xy: ArrayLike, name: str, notes: list[str]
    ) -> tuple[tuple[int, int], NDArray[np.float64]]:
        """The cell of world point `xy` and the point the path should start or end at:
        `xy` itself, or with ``snap=True`` the nearest point on the map, or the centre of
        the nearest free cell when its own is blocked."""
        p = np.asarray(xy, dtype=np.float64).ravel()
        if p.shape not in ((2,), (3,)) or not np.all(np.isfinite(p)):
            raise InputError(f"{name}: expected a finite point (x, y) or pose (x, y, theta)")
        p = p[:2]  # a pose's heading does not matter to the path
        on_map = p
        if self.snap:
            # Off the map (a lost robot, say): start from the nearest cell on it.
            x0, y0, x1, y1 = self.costmap.grid.extent
            eps = 1e-6 * self.costmap.grid.resolution
            on_map = np.clip(p, [x0 + eps, y0 + eps], [x1 - eps, y1 - eps])
            if not np.array_equal(on_map, p):
                notes.append(f"{name} ({p[0]:g}, {p[1]:g}) is off the map; planning from its edge")
        cell = self.costmap.cell_of(on_map, name)
        if not self.costmap.blocked[cell]:
            return cell, on_map
        if not self.snap:
            raise InputError(
                f"{name}: ({p[0]:g}, {p[1]:g}) is blocked: inside an obstacle, within the "
                "robot's inflation radius of one, or (flow-only) where nobody was seen (use "
                "--snap / snap=True to move it to the nearest free cell)"
            )
        free = self.costmap.nearest_free(cell)
        moved = self.costmap.center(np.array([free]))[0]
        notes.append(f"{name} snapped from ({p[0]:g}, {p[1]:g}) to ({moved[0]:g}, {moved[1]:g})")
        return free, moved

    def _make(
        self,
        found: tuple[NDArray[np.int64], float] | None,
        notes: list[str],
        start: NDArray[np.float64],
        goal: NDArray[np.float64],
    ) -> Plan:
        """The `Plan` of a search result, from point `start` to point `goal` (m)."""
        if found is None:
            empty = np.zeros((0, 2))
            return Plan(empty.astype(np.int64), empty, float("inf"), float("inf"), tuple(notes))
        cells, cost = found
        xy = self.costmap.center(cells)
        xy[0], xy[-1] = start, goal  # one cell: the goal
        length = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
        return Plan(cells, xy, float(cost), length, tuple(notes))


class AStarPlanner(GridPlanner):
    """A* on the costmap, planned once.

    Parameters
    ----------
    costmap, snap
        As in `GridPlanner`.
    flow
        Use the crowd-flow costs (``astar-social``) or distance alone
        (``astar-shortest``).
    """

    def __init__(self, costmap: Costmap, flow: bool, snap: bool = False) -> None:
        super().__init__(costmap, snap)
        self.flow = flow
        self.name = "astar-social" if flow else "astar-shortest"

    def plan(self, start: ArrayLike, goal: ArrayLike) -> Plan:
        notes: list[str] = []
        s, start_xy = self._resolve(start, "start", notes)
        g, goal_xy = self._resolve(goal, "goal", notes)
        costs = self.costmap.move_costs(flow=self.flow)
        # Distance-only moves cost exactly their length, so the full resolution is exact.
        h = self.costmap.h_scale if self.flow else self.costmap.grid.resolution
        return self._make(shortest_path(costs, s, g, h), notes, start_xy, goal_xy)


class CrowdPlanner(GridPlanner):
    """D* Lite on the crowd-flow costs, repaired as the robot moves and sees the crowd.

    `update` moves the search's start to the robot's cell, passes D* Lite the window of
    moves whose cost changed under the live layer, repairs, and hands the repaired path
    over only if it beats the rest of the current one by ``replan_margin`` (see the
    module docstring).

    Parameters
    ----------
    costmap, snap
        As in `GridPlanner`.
    replan_margin
        Share of the current path's remaining cost by which a new path must be cheaper
        to replace it, in [0, 1).
    """

    name = "crowdplanner"

    def __init__(self, costmap: Costmap, snap: bool = False, replan_margin: float = 0.1) -> None:
        if costmap.params.heuristic != "admissible":
            raise InputError(
                "crowdplanner: D* Lite needs the admissible heuristic (an inconsistent one "
                "breaks its repair); the 'paper' heuristic is available to the A* planners"
            )
        if not (np.isfinite(replan_margin) and 0.0 <= replan_margin < 1.0):
            raise InputError(f"replan_margin: expected a share in [0, 1), got {replan_margin!r}")
        super().__init__(costmap, snap)
        self.replan_margin = float(replan_margin)
        self._search: DStarLite | None = None
        self._costs: NDArray[np.float64] | None = None
        self._current: Plan | None = None
        self._goal_xy = np.zeros(2)

    def plan(self, start: ArrayLike, goal: ArrayLike) -> Plan:
        notes: list[str] = []
        s, start_xy = self._resolve(start, "start", notes)
        g, self._goal_xy = self._resolve(goal, "goal", notes)
        self._costs = self.costmap.move_costs(flow=True)
        self._search = DStarLite(self._costs, s, g, self.costmap.h_scale)
        self._current = self._make(self._search.plan(), notes, start_xy, self._goal_xy)
        return self._current

    def update(self, pose: ArrayLike, live: LiveFlow | None = None) -> Plan | None:
        """Repair from the robot's cell under the live layer (see the class docstring);
        a `Plan` that was not found means the goal can no longer be reached."""
        if self._search is None or self._costs is None or self._current is None:
            raise InputError("update: call plan(start, goal) first")
        notes: list[str] = []
        s, start_xy = self._resolve(pose, "pose", notes)
        self._search.move_start(s)
        costs = self.costmap.move_costs(flow=True, live=live)
        changed = np.argwhere(np.any(costs != self._costs, axis=2))
        if len(changed):
            (r0, c0), (r1, c1) = changed.min(axis=0), changed.max(axis=0) + 1
            self._search.update(int(r0), int(c0), costs[r0:r1, c0:c1])
            self._costs = costs
        repaired = self._make(self._search.plan(), notes, start_xy, self._goal_xy)
        if not repaired.found:
            self._current = repaired
            return repaired
        rest = self._remaining_cost(s, costs)
        if repaired.cost < (1.0 - self.replan_margin) * rest:
            self._current = repaired
            return repaired
        return None

    def _remaining_cost(self, cell: tuple[int, int], costs: NDArray[np.float64]) -> float:
        """Cost under `costs` of the current path from its cell nearest to `cell` (the
        robot's), plus the steps back onto it at the cost of moving without flow (one
        resolution per cell); inf when a move of it is blocked or there is no path."""
        assert self._current is not None
        path = self._current.cells
        if len(path) == 0:  # no current path: any path is better
            return float("inf")
        gap = np.abs(path - np.asarray(cell)).max(axis=1)  # Chebyshev distance in cells
        j = int(np.argmin(gap))
        rest = path[j:]
        step = rest[1:] - rest[:-1]
        # direction index of each move in OFFSETS' order
        lookup = {(int(dr), int(dc)): d for d, (dr, dc) in enumerate(OFFSETS)}
        dirs = np.array([lookup[(int(a), int(b))] for a, b in step], dtype=np.int64)
        along = float(costs[rest[:-1, 0], rest[:-1, 1], dirs].sum()) if len(dirs) else 0.0
        return along + float(gap[j]) * self.costmap.grid.resolution  # back on it, no flow

    @property
    def expansions(self) -> int:
        """Cells expanded by the last search (0 before the first)."""
        return 0 if self._search is None else self._search.expansions


def make_planner(
    name: str, costmap: Costmap, snap: bool = False, replan_margin: float = 0.1
) -> GridPlanner:
    """The planner called `name` (one of `PLANNERS`); `replan_margin` is
    `CrowdPlanner`'s."""
    if name == "astar-shortest":
        return AStarPlanner(costmap, flow=False, snap=snap)
    if name == "astar-social":
        return AStarPlanner(costmap, flow=True, snap=snap)
    if name == "crowdplanner":
        return CrowdPlanner(costmap, snap=snap, replan_margin=replan_margin)
    raise InputError(f"planner: expected one of {', '.join(PLANNERS)}, got {name!r}")
