"""Path following: a carrot on the planned path, turned into a velocity request.

The follower sees a path and the robot's (estimated) pose, nothing else (nav2's controller
seam). Its request goes to the robot's reactive collision avoidance, which bends it around
people; the follower itself ignores them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError


class CarrotFollower:
    """Head for the point `lookahead` metres further along the path than the robot.

    The robot's progress along the path only moves forward (the nearest path point is
    searched from the last one on, within ``search_window`` metres), so a path that passes
    near itself does not make the carrot jump back.

    Parameters
    ----------
    path : (N, 2)
        Waypoints, world frame, m (N >= 1).
    max_speed
        Requested speed, m/s.
    lookahead
        Carrot distance along the path, m.
    slow_radius
        Within this distance of the goal the requested speed falls linearly to zero, m.
    search_window
        How far ahead along the path the progress search looks, m.
    """

    def __init__(
        self,
        path: ArrayLike,
        max_speed: float,
        lookahead: float = 1.0,
        slow_radius: float = 1.0,
        search_window: float = 5.0,
    ) -> None:
        p = as_array(path, "path", ncols=2)
        if len(p) == 0:
            raise InputError("path: expected at least one waypoint")
        self.max_speed = positive(max_speed, "max_speed")
        self.lookahead = positive(lookahead, "lookahead")
        self.slow_radius = positive(slow_radius, "slow_radius")
        self.search_window = positive(search_window, "search_window")
        self._set_path(p)

    def _set_path(self, p: NDArray[np.float64]) -> None:
        self.path = p
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        self._s = np.concatenate(([0.0], np.cumsum(seg)))  # arc length at each waypoint
        self._progress = 0.0

    def follow(self, path: ArrayLike) -> None:
        """Switch to a new path (a replan). The robot's progress on it is where the robot
        projects onto it at the next `command` (searched from its start), so a path that
        starts at the centre of the robot's cell does not send the robot back there."""
        p = as_array(path, "path", ncols=2)
        if len(p) == 0:
            raise InputError("path: expected at least one waypoint")
        self._set_path(p)

    @property
    def goal(self) -> NDArray[np.float64]:
        """The path's last point, world frame, m."""
        end: NDArray[np.float64] = self.path[-1]
        return end

    def command(self, pose: ArrayLike) -> NDArray[np.float64]:
        """Velocity request in the robot frame (x forward, y left), m/s, shape (2,).

        Parameters
        ----------
        pose
            The robot's (x, y, theta), world frame (m, rad).
        """
        q = as_array(pose, "pose")
        xy = q[:2]
        self._progress = self._advance(xy)
        target = self._point_at(self._progress + self.lookahead)
        to_target = target - xy
        dist = float(np.linalg.norm(to_target))
        if dist < 1e-9:
            return np.zeros(2)
        remaining = float(np.linalg.norm(self.goal - xy))
        speed = self.max_speed * min(1.0, remaining / self.slow_radius)
        world = to_target / dist * speed
        c, s = np.cos(q[2]), np.sin(q[2])
        return np.array([c * world[0] + s * world[1], -s * world[0] + c * world[1]])

    def _advance(self, xy: NDArray[np.float64]) -> float:
        """Arc length of the path point nearest `xy` within the search window ahead."""
        if len(self.path) == 1:
            return 0.0
        a, b = self.path[:-1], self.path[1:]
        ab = b - a
        len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / len2, 0.0, 1.0)
        s = self._s[:-1] + t * np.sqrt(len2)
        window = (self._s[1:] >= self._progress) & (
            self._s[:-1] <= self._progress + self.search_window
        )
        dist = np.linalg.norm(a + t[:, None] * ab - xy, axis=1)
        dist = np.where(window, dist, np.inf)
        best = int(np.argmin(dist))
        return max(self._progress, float(s[best]))

    def _point_at(self, s: float) -> NDArray[np.float64]:
        s = min(max(s, 0.0), float(self._s[-1]))
        i = int(np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self.path) - 2))
        if len(self.path) == 1:
            only: NDArray[np.float64] = self.path[0]
            return only
        span = self._s[i + 1] - self._s[i]
        t = 0.0 if span <= 0 else (s - self._s[i]) / span
        point: NDArray[np.float64] = self.path[i] + t * (self.path[i + 1] - self.path[i])
        return point
