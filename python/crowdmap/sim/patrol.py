"""A waypoint patrol for simulated runs that need the robot to move (mapping, demos).

It steers from the robot's *true* pose, so it belongs to the simulator, not to the robot:
navigation from the robot's own estimate is the planner's job.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.geometry import world_to_robot


class Patrol:
    """Drive through `waypoints` in a loop.

    Parameters
    ----------
    waypoints
        Shape (W, 2), world frame, m; at least 2.
    speed
        Requested speed, m/s.
    reach
        A waypoint counts as reached within this distance, m.
    """

    def __init__(self, waypoints: ArrayLike, speed: float = 0.6, reach: float = 0.8) -> None:
        self.waypoints = as_array(waypoints, "waypoints", ncols=2)
        if self.waypoints.shape[0] < 2:
            raise InputError("waypoints: a patrol needs at least 2 waypoints")
        self.speed = positive(speed, "speed")
        self.reach = positive(reach, "reach")
        self.index = 0

    def command(self, pose: ArrayLike) -> NDArray[np.float64]:
        """The velocity to ask for at `pose` (x, y, theta): (vx, vy) robot frame, m/s."""
        p = as_array(pose, "pose")
        if np.hypot(*(self.waypoints[self.index] - p[:2])) < self.reach:
            self.index = (self.index + 1) % len(self.waypoints)
        ahead = world_to_robot(self.waypoints[self.index][None, :], p)[0]
        return ahead / max(np.hypot(*ahead), 1e-9) * self.speed
