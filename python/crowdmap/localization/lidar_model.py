"""The lidar likelihood-field measurement model (AMCL's baseline).

The static map is an occupancy grid; its distance transform gives, for any point, the
distance to the nearest obstacle. A beam of range r from a particle's pose ends at a point
whose distance d to the nearest obstacle scores

    p = z_hit * exp(-d^2 / (2 sigma_hit^2)) + z_rand / max_range

(nav2 AMCL's ``likelihood_field`` model with its defaults z_hit = z_rand = 0.5,
sigma_hit = 0.2 m, max_beams = 60; beams at the maximum range carry no endpoint and are
skipped, as there). A particle's log-likelihood is the sum of log p over the beams used;
AMCL instead adds p^3 over the beams, an ad-hoc sharpening that is not a likelihood.
People are not in the map, which is the point: in a crowd they end many beams short.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from crowdmap import _core
from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.grid import Grid


class LikelihoodFieldModel:
    """Log-likelihood of a lidar scan for particle poses, against a static occupancy grid.

    Parameters
    ----------
    grid, occupied
        The occupancy grid: `grid` and a boolean array of its shape, True = obstacle.
    beam_angles
        Shape (B,): the scan's beam directions in the robot frame, rad.
    max_range
        The lidar's maximum range, m.
    z_hit, z_rand, sigma_hit
        Mixture weights and the hit spread (m), nav2's defaults.
    max_beams
        Beams used per update, evenly spaced over the scan.
    max_distance
        Distances to obstacles are capped here (m); also the distance off the grid.
    """

    def __init__(
        self,
        grid: Grid,
        occupied: ArrayLike,
        beam_angles: ArrayLike,
        max_range: float = 10.0,
        z_hit: float = 0.5,
        z_rand: float = 0.5,
        sigma_hit: float = 0.2,
        max_beams: int = 60,
        max_distance: float = 2.0,
    ) -> None:
        occ = np.asarray(occupied, dtype=bool)
        if occ.shape != grid.shape:
            raise InputError(f"occupied: expected shape {grid.shape}, got {occ.shape}")
        angles = as_array(beam_angles, "beam_angles")
        if angles.ndim != 1 or angles.size == 0:
            raise InputError("beam_angles: expected a non-empty 1-D array of angles")
        if not (0.0 <= z_hit and 0.0 <= z_rand and z_hit + z_rand > 0):
            raise InputError(f"z_hit, z_rand: expected weights >= 0, got {z_hit}, {z_rand}")
        if int(max_beams) != max_beams or max_beams < 1:
            raise InputError(f"max_beams: expected an integer >= 1, got {max_beams!r}")
        self.grid = grid
        self.max_range = positive(max_range, "max_range")
        self.sigma_hit = positive(sigma_hit, "sigma_hit")
        self.max_distance = positive(max_distance, "max_distance")
        self.z_hit, self.z_rand = float(z_hit), float(z_rand)
        self.scan_size = int(angles.size)
        step = max(1, angles.size // int(max_beams))
        self.beams = np.arange(0, angles.size, step)[: int(max_beams)]
        self.beam_angles = angles[self.beams]
        distance = ndimage.distance_transform_edt(~occ) * grid.resolution if occ.any() else None
        self.distance = (
            np.full(grid.shape, self.max_distance)
            if distance is None
            else np.minimum(distance, self.max_distance)
        )
        # log p per cell, computed once (AMCL precomputes its field likewise): an update is
        # then a lookup per beam end, with the same values as evaluating p there.
        self._log_p = np.ascontiguousarray(self._log_p_of(self.distance))
        self._log_p_off = float(self._log_p_of(np.array([self.max_distance]))[0])

    def log_likelihood(self, poses: ArrayLike, ranges: ArrayLike) -> NDArray[np.float64]:
        """Sum over the used beams of log p, for every pose.

        Parameters
        ----------
        poses
            Shape (P, 3), world frame.
        ranges
            Shape (B,): the full scan, m (beams at `max_range` are skipped).

        Returns
        -------
        ndarray, shape (P,)
        """
        p = as_array(poses, "poses", ncols=3)
        scan = as_array(ranges, "ranges")
        if scan.shape != (self.scan_size,):
            raise InputError(
                f"ranges: expected the full scan of shape ({self.scan_size},), got {scan.shape}"
            )
        r = scan[self.beams]
        use = r < self.max_range - 1e-6
        r, a = r[use], self.beam_angles[use]
        if r.size == 0:
            return np.zeros(p.shape[0])
        # One pass over particles x beams in the Rust core (src/lidar.rs; equal to the
        # numpy formula in the tests): numpy took 350 ms for 100,000 particles x 60 beams,
        # over the 100 ms target (benchmarks/localizer_update.py).
        g = self.grid
        return _core.lidar_log_likelihood(
            p, r, a, g.origin, g.resolution, self._log_p, self._log_p_off
        )

    def _log_p_of(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        """log p of beam ends at distance `d` (m) from the nearest obstacle."""
        like = self.z_hit * np.exp(-(d**2) / (2 * self.sigma_hit**2)) + self.z_rand / self.max_range
        return np.log(like)

    @property
    def n_beams(self) -> int:
        """Beams used per update (before skipping max-range readings)."""
        return int(self.beams.size)
