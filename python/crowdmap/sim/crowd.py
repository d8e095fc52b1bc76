"""Where each pedestrian of a scene is heading: route following and respawn (no physics).

The physics (collision avoidance, kinematics) belongs to the simulation engine; this
module only decides, every step, the point each person walks towards:

- a loop walker heads for the next waypoint of its loop, shifted sideways by the person's
  lateral offset (uniform in [-width/2, width/2], plus ``keep_right`` to the right of the
  direction of travel);
- a flow walker goes from a random point of a source region through the ``via`` points to
  a random point of a sink region; when it arrives it is moved back to a free spot in a
  source region and starts a new journey, so every group keeps its size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from crowdmap.errors import InputError
from crowdmap.sim.scene import FlowRoute, LoopRoute, Region, Scene

#: A walker is at its waypoint within this distance, m.
REACH = 1.0
#: Slower than this, m/s, a walker counts as standing still.
STILL_SPEED = 0.1
#: A walker standing still this long, s, is stuck and replaced by a newcomer.
STUCK_AFTER = 10.0
#: Candidate spots tried per placement before settling for the least crowded one.
_PLACEMENT_TRIES = 50


@dataclass(frozen=True)
class Walkers:
    """Fixed properties of every pedestrian, index = pedestrian id.

    Attributes
    ----------
    group : (N,) int64
        Index into ``scene.pedestrians``.
    radius, speed : (N,) float64
        Disc radius (m) and preferred speed (m/s).
    offset : (N,) float64
        Signed lateral offset from the route, m, positive to the right of travel.
    """

    group: NDArray[np.int64]
    radius: NDArray[np.float64]
    speed: NDArray[np.float64]
    offset: NDArray[np.float64]


class Crowd:
    """Route state of every pedestrian of `scene`.

    Parameters
    ----------
    scene
        The scene whose groups define the routes.
    rng
        Generator for speeds, offsets, placements and journeys.
    """

    def __init__(self, scene: Scene, rng: np.random.Generator) -> None:
        self.scene = scene
        self.rng = rng
        groups, radius, speed, offset = [], [], [], []
        for gi, g in enumerate(scene.pedestrians):
            n = scene.group_size(g)
            groups.append(np.full(n, gi))
            radius.append(np.full(n, g.radius))
            s = rng.normal(g.speed.mean, g.speed.std, n)
            speed.append(np.clip(s, g.speed.min, g.speed.max))
            width, keep = g.route.width, g.route.keep_right
            offset.append(rng.uniform(-width / 2, width / 2, n) + keep)
        self.walkers = Walkers(
            np.concatenate(groups),
            np.concatenate(radius),
            np.concatenate(speed),
            np.concatenate(offset),
        )
        n = self.walkers.group.size
        self._path: list[NDArray[np.float64]] = [np.empty((0, 2))] * n  # offset waypoints
        self._next = np.zeros(n, dtype=np.int64)  # index into _path of the current target
        self._target = np.zeros((n, 2))  # _path[i][_next[i]], kept in step
        self._origin = np.zeros((n, 2))  # where the current leg started
        self._loops = np.array([isinstance(g.route, LoopRoute) for g in scene.pedestrians])
        self._still = np.zeros(n)  # seconds each walker has been standing still
        self._segments = _static_segments(scene)
        self.n_respawns = 0
        self.n_replaced = 0

    def __len__(self) -> int:
        return int(self.walkers.group.size)

    # ------------------------------------------------------------------ start

    def initial_positions(self, keep_clear: ArrayLike | None = None) -> NDArray[np.float64]:
        """Place everyone on their route, spread along it, without overlaps.

        Parameters
        ----------
        keep_clear
            Optional (x, y) of the robot's start: nobody is placed within 0.5 m of it.

        Returns
        -------
        ndarray, shape (N, 2)
            World positions, metres. Also sets each person's first target.
        """
        placed = np.empty((len(self), 2))
        # The robot (radius <= 0.25 m) counts as one more person already placed.
        robot = np.empty((0, 2)) if keep_clear is None else np.asarray(keep_clear)[None, :2]
        for i in range(len(self)):
            g = self.scene.pedestrians[self.walkers.group[i]]
            if isinstance(g.route, LoopRoute):
                self._path[i] = _offset_path(
                    np.asarray(g.route.loop), self.walkers.offset[i], closed=True
                )
            else:
                self._path[i] = self._journey(i, g.route)
            placed[i] = self._place_on_path(i, np.vstack((robot, placed[:i])))
        return placed

    def _place_on_path(self, i: int, others: NDArray[np.float64]) -> NDArray[np.float64]:
        """Put person i at the least crowded of several uniform points along its path."""
        path = self._path[i]
        closed = self._loops[self.walkers.group[i]]
        legs = np.concatenate((path, path[:1])) if closed else path
        length = np.linalg.norm(np.diff(legs, axis=0), axis=1)
        # Each try is a leg drawn in proportion to its length, then a point along it: the
        # same draws, in the same order, as rng.choice(p=...) and rng.uniform() per try.
        cdf = np.cumsum(length / length.sum())
        cdf /= cdf[-1]
        u = self.rng.random((_PLACEMENT_TRIES, 2))
        leg = cdf.searchsorted(u[:, 0], side="right")
        tries = legs[leg] + u[:, 1:] * (legs[leg + 1] - legs[leg])
        best = self._least_crowded(tries, others, self.walkers.radius[i])
        spot = tries[best]
        self._next[i] = (leg[best] + 1) % len(path)
        self._target[i] = path[self._next[i]]
        self._origin[i] = spot
        return spot

    def _journey(self, i: int, route: FlowRoute) -> NDArray[np.float64]:
        """A new source -> via -> sink path for person i."""
        journeys = route.journeys()
        source, sink = journeys[int(self.rng.integers(len(journeys)))]
        a = _uniform_in(source, self.rng)
        b = _uniform_in(sink, self.rng)
        if route.via:
            via = _offset_path(
                np.asarray([a, *route.via, b]), self.walkers.offset[i], closed=False
            )[1:-1]
            return np.vstack((a, via, b))
        return np.vstack((a, b))

    def _least_crowded(
        self, candidates: NDArray[np.float64], others: NDArray[np.float64], radius: float
    ) -> int:
        """Index of the first candidate (C, 2) clear of others and geometry, else of the one
        with the most room."""
        c = candidates
        room = np.full(len(c), np.inf)
        if len(others):
            d = np.linalg.norm(c[:, None, :] - others[None, :, :], axis=2)
            room = d.min(axis=1) - 2 * radius
        if self.scene.obstacles or self.scene.walls:
            clear = shapely.distance(shapely.points(c), self._segments) - radius
            room = np.minimum(room, clear)
        ok = np.flatnonzero(room > 0.05)
        return int(ok[0]) if ok.size else int(np.argmax(room))

    # ------------------------------------------------------------------ steps

    def targets(
        self,
        positions: NDArray[np.float64],
        velocities: NDArray[np.float64],
        dt: float,
        keep_clear: ArrayLike | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Advance everyone who reached their target; respawn arrived flow walkers and
        replace stuck walkers.

        Parameters
        ----------
        positions, velocities
            Current world positions (m) and velocities (m/s), shape (N, 2) each.
        dt
            Time since the previous call, s.
        keep_clear
            Optional (x, y) of the robot: a newcomer is placed clear of it as of everyone
            else (as in `initial_positions`), never on top of it.

        Returns
        -------
        targets : ndarray, shape (N, 2)
            The point each person should walk towards now.
        respawned : ndarray of int64
            Indices of the people moved back to a source this step.
        respawn_at : ndarray, shape (len(respawned), 2)
            Where they must be placed.
        """
        p = np.asarray(positions, dtype=np.float64).copy()
        if p.shape != (len(self), 2) or np.shape(velocities) != p.shape:
            raise InputError(
                f"positions, velocities: expected shape ({len(self)}, 2), got {p.shape}"
            )
        robot = np.empty((0, 2)) if keep_clear is None else np.asarray(keep_clear)[None, :2]
        speed = np.linalg.norm(velocities, axis=1)
        self._still = np.where(speed < STILL_SPEED, self._still + dt, 0.0)
        # Arrived: near the target, or pushed past it (beyond the line through the target
        # across the leg). Without the second test a walker shoved past its waypoint
        # in a dense crowd turns back against the flow, and the flow jams.
        leg = self._target - self._origin
        passed = np.einsum("ij,ij->i", p - self._target, leg) > 0
        near = np.linalg.norm(p - self._target, axis=1) < REACH
        arrived = np.flatnonzero(near | passed)
        respawned, spots = [], []
        stuck = np.flatnonzero(self._still >= STUCK_AFTER - 1e-9)
        for i in stuck.tolist():
            g = self.scene.pedestrians[self.walkers.group[i]]
            if isinstance(g.route, LoopRoute):
                spot = self._place_on_path(i, np.vstack((np.delete(p, i, axis=0), robot)))
            else:
                spot = self._new_journey(i, g.route, p, robot)
            self._still[i] = 0.0
            respawned.append(i)
            spots.append(spot)
            p[i] = spot
        self.n_replaced += len(stuck)
        if stuck.size:
            arrived = np.setdiff1d(arrived, stuck)
        for i in arrived.tolist():
            self._origin[i] = self._target[i]
            g = self.scene.pedestrians[self.walkers.group[i]]
            if isinstance(g.route, LoopRoute):
                self._next[i] = (self._next[i] + 1) % len(self._path[i])
            elif self._next[i] + 1 < len(self._path[i]):
                self._next[i] += 1
            else:
                spot = self._new_journey(i, g.route, p, robot)
                respawned.append(i)
                spots.append(spot)
                p[i] = spot
            self._target[i] = self._path[i][self._next[i]]
        self.n_respawns += len(respawned) - len(stuck)
        return (
            self.current_targets(),
            np.asarray(respawned, dtype=np.int64),
            np.asarray(spots, dtype=np.float64).reshape(-1, 2),
        )

    def _new_journey(
        self, i: int, route: FlowRoute, positions: NDArray[np.float64], robot: NDArray[np.float64]
    ) -> NDArray:
        """Send flow walker i on a new journey from a free spot of a source, clear of the
        others (`positions`, N x 2) and the `robot` (0 or 1 x 2); returns the spot."""
        journey = self._journey(i, route)
        # the robot goes last, so index i is still walker i
        spot = self._respawn_spot(i, route, np.vstack((positions, robot)), journey[0])
        self._path[i] = np.vstack((spot, journey[1:]))
        self._next[i] = 1
        self._origin[i] = spot
        self._target[i] = self._path[i][1]
        return spot

    def _respawn_spot(
        self, i: int, route: FlowRoute, positions: NDArray[np.float64], first: NDArray
    ) -> NDArray[np.float64]:
        """A free spot in the source region containing `first` (or `first` itself)."""
        source = min(route.sources, key=lambda s: np.hypot(*(np.asarray(s.center) - first)))
        candidates = np.vstack((first, _uniform_in(source, self.rng, _PLACEMENT_TRIES)))
        near = np.linalg.norm(positions - first, axis=1) < max(source.size) + 2.0
        near[i] = False
        best = self._least_crowded(candidates, positions[near], self.walkers.radius[i])
        return candidates[best]

    def current_targets(self) -> NDArray[np.float64]:
        """Each person's current target point, shape (N, 2), metres."""
        return self._target.copy()


def _uniform_in(region: Region, rng: np.random.Generator, n: int | None = None) -> NDArray:
    """A uniform point (2,) of `region`, or `n` of them (n, 2), m."""
    (cx, cy), (w, h) = region.center, region.size
    # rng.uniform(low, high) is low + (high - low) * rng.random(): the same draws in the
    # same order as one point after another.
    u = rng.random(2 if n is None else (n, 2))
    return np.array([cx, cy]) + (np.array([-w / 2, -h / 2]) + np.array([w, h]) * u)


def _offset_path(points: NDArray[np.float64], offset: float, closed: bool) -> NDArray:
    """Shift each waypoint `offset` metres to the right of the leg arriving at it."""
    prev = np.roll(points, 1, axis=0) if closed else np.vstack((points[:1], points[:-1]))
    d = points - prev
    if not closed:
        d[0] = points[1] - points[0]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    right = np.column_stack((d[:, 1], -d[:, 0]))
    return points + offset * right


def _static_segments(scene: Scene) -> shapely.Geometry:
    """All walls and obstacle outlines as one geometry (for clearance tests)."""
    parts = [shapely.LineString(w) for w in scene.walls]
    parts += [o.shape for o in scene.obstacles]
    return shapely.union_all(parts) if parts else shapely.GeometryCollection()
