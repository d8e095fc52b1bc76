"""The paper's imaginary bird's-eye camera: every pedestrian's movements, exactly (or, as an
ideal tracker, those of every pedestrian within a distance band of the robot)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from crowdmap._validation import positive
from crowdmap.errors import InputError
from crowdmap.sim.episode import Truth


class BirdsEyeCamera:
    """Every pedestrian's `dt`-second movements, from the episode's ground truth.

    Feed it every step's `Truth`; every `dt` seconds it returns the movement of each
    pedestrian present at both ends of the window, as world-frame observations
    [x, y, l, theta] (touching windows, like `observations_from_tracks` with stride = dt).
    A person who respawned got a new id, so no movement spans a respawn.

    Parameters
    ----------
    dt
        Window length, s; a multiple of the episode's step.
    around_robot
        (near, far), m: keep only the movements that start between `near` and `far`
        (inclusive) from the robot's position at the window's start: an ideal tracker
        (no occlusion, misses or noise) of range `far`, for telling what a robot's
        tracker misses from what its range and presence decide. None (default): everyone.
    """

    def __init__(self, dt: float = 1.0, around_robot: tuple[float, float] | None = None) -> None:
        self.dt = positive(dt, "dt")
        if around_robot is not None:
            band = np.asarray(around_robot, dtype=np.float64).reshape(-1)
            if band.size != 2 or not 0.0 <= band[0] <= band[1]:
                raise InputError(
                    "around_robot: expected (near, far) with 0 <= near <= far, "
                    f"got {around_robot!r}"
                )
            around_robot = (float(band[0]), float(band[1]))
        self.around_robot = around_robot
        self._last: Truth | None = None

    def add(self, truth: Truth) -> NDArray[np.float64]:
        """Observations completed at `truth.time`, shape (M, 4) (often M = 0)."""
        if self._last is None or truth.time < self._last.time:
            self._last = truth
            return np.empty((0, 4))
        if truth.time - self._last.time < self.dt - 1e-9:
            return np.empty((0, 4))
        _, a, b = np.intersect1d(self._last.ids, truth.ids, assume_unique=True, return_indices=True)
        start = self._last.xy[a]
        d = truth.xy[b] - start
        out = np.column_stack((start, np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0])))
        if self.around_robot is not None:
            near, far = self.around_robot
            r = np.hypot(*(start - self._last.robot_pose[:2]).T)
            out = out[(r >= near) & (r <= far)]
        self._last = truth
        return out
