"""The paper's imaginary bird's-eye camera: every pedestrian's movements, exactly."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from crowdmap._validation import positive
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
    """

    def __init__(self, dt: float = 1.0) -> None:
        self.dt = positive(dt, "dt")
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
        self._last = truth
        return np.column_stack((start, np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0])))
