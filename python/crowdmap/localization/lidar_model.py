"""The lidar likelihood-field measurement model (AMCL's baseline), aware of people.

The static map is an occupancy grid; its distance transform gives, for any point, the
distance to the nearest obstacle surface (an occupied cell with a free neighbour). A beam
of range r from a particle's pose ends at a point whose distance d to the nearest surface
scores

    p = z_hit * exp(-d^2 / (2 sigma_hit^2)) + z_rand / max_range

(nav2 AMCL's ``likelihood_field`` model with its defaults z_hit = z_rand = 0.5,
sigma_hit = 0.2 m, max_beams = 60; beams at the maximum range carry no endpoint and are
skipped, as there). A particle's log-likelihood is the sum of log p over the beams used;
AMCL instead adds p^3 over the beams, an ad-hoc sharpening that is not a likelihood.

The distance is to the surface, not to the nearest occupied cell, because a beam stops at
an obstacle's surface: a map a robot builds marks the cells where its beams ended and
leaves the inside of a fountain or a pillar unknown, but a map rasterised from geometry
(`crowdmap.sim.occupancy`) fills it. Against a filled obstacle every end point inside it
scores as a perfect hit, so a particle placed too close to the obstacle loses nothing for
the beams that then end inside; the filter drifts towards obstacles, and where they are
round (a fountain, with the rest of the map out of range) that drift becomes a drift along
the obstacle, which the scan cannot see. Against the surface, an end point inside is as
unlikely as one at the same depth outside.

People are not in the map, which is the point: in a crowd they end many beams short, and
scoring those beams as if they hit the map pulls particles toward wherever a wall, planter
or lamp lines up with the people. Two filters remove them before scoring:

* people the robot's tracker sees: a beam whose end point lies within ``people_margin`` of
  a tracked person is left out (it most likely hit that person);
* people it does not see (beyond its range, occluded or missed): nav2's beam skipping. A
  beam is left out when fewer than ``beam_skip_threshold`` of the particles put its end
  point within ``beam_skip_distance`` of a map obstacle; if more than
  ``beam_skip_error_threshold`` of the beams would be left out, none is (the particles
  disagree with the scan, probably because the filter has lost the robot, and skipping
  would hide that).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from crowdmap import _core
from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.grid import Grid


def _fraction(value: float, name: str) -> float:
    """Return `value` as a float if it is in [0, 1], else raise `InputError` naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number in [0, 1], got {value!r}") from None
    if not 0.0 <= v <= 1.0:
        raise InputError(f"{name}: expected a number in [0, 1], got {value!r}")
    return v


class LikelihoodFieldModel:
    """Log-likelihood of a lidar scan for particle poses, against a static occupancy grid.

    Parameters
    ----------
    grid, occupied
        The occupancy grid: `grid` and a boolean array of its shape, True = obstacle
        (filled or surface only: distances are to the surface either way).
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
    people_margin
        A beam whose end point lies within this distance (m, >= 0) of a tracked person's
        position is left out. The default 0.5 m is a person's radius (0.25 m: a beam ends
        on the body's near side, a radius from the tracked centre), three standard
        deviations of the tracker's position noise (3 x 0.05 m per axis, the simulated
        tracker's) and 0.1 m for bodies that are not discs and move between the track
        and the scan. Beams that pass through a tracked person's disc and end beyond it
        are kept: the person did not stop them, so they ended on something the map may
        explain.
    beam_skip
        Whether to skip beams most particles cannot explain (nav2's ``do_beamskip``). On by
        default, unlike nav2: in a crowd many beams end on people the tracker does not
        report (it sees 5 m of the lidar's 10 m, and misses occluded people), and these
        end in free space for nearly every particle, which is what skipping removes; on
        an empty scene with a converged filter it keeps almost every beam. Its cost is a
        second pass over particles x beams. Its risk, as in nav2: while the particles are
        split between hypotheses, beams only a minority can explain are dropped, which
        favours the majority; the error threshold bounds it.
    beam_skip_distance
        A beam end agrees with the map when its cell is closer than this (m, > 0) to an
        obstacle's surface (nav2's default 0.5 m). Beam ends off the grid never agree.
    beam_skip_threshold
        In [0, 1]: a beam is kept when at least this fraction of the particles agree on it
        (nav2's default 0.3), counted unweighted as nav2 does.
    beam_skip_error_threshold
        In [0, 1]: when more than this fraction of the beams would be skipped, every beam
        is used (nav2's default 0.9).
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
        people_margin: float = 0.5,
        beam_skip: bool = True,
        beam_skip_distance: float = 0.5,
        beam_skip_threshold: float = 0.3,
        beam_skip_error_threshold: float = 0.9,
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
        try:
            margin = float(people_margin)
        except (TypeError, ValueError):
            margin = float("nan")
        if not (np.isfinite(margin) and margin >= 0):
            raise InputError(f"people_margin: expected a number >= 0 (m), got {people_margin!r}")
        if not isinstance(beam_skip, bool | np.bool_):
            raise InputError(f"beam_skip: expected True or False, got {beam_skip!r}")
        self.grid = grid
        self.max_range = positive(max_range, "max_range")
        self.sigma_hit = positive(sigma_hit, "sigma_hit")
        self.max_distance = positive(max_distance, "max_distance")
        self.z_hit, self.z_rand = float(z_hit), float(z_rand)
        self.people_margin = margin
        self.beam_skip = bool(beam_skip)
        self.beam_skip_distance = positive(beam_skip_distance, "beam_skip_distance")
        self.beam_skip_threshold = _fraction(beam_skip_threshold, "beam_skip_threshold")
        self.beam_skip_error_threshold = _fraction(
            beam_skip_error_threshold, "beam_skip_error_threshold"
        )
        self.scan_size = int(angles.size)
        # beam k * B // n for n = min(B, max_beams): every step-th beam when n divides B,
        # otherwise as evenly over the whole scan as whole beams allow
        used = min(self.scan_size, int(max_beams))
        self.beams = np.arange(used) * self.scan_size // used
        self.beam_angles = angles[self.beams]
        # unit vectors of the used beams in the robot frame, for the people test
        self._beam_dirs = np.column_stack((np.cos(self.beam_angles), np.sin(self.beam_angles)))
        # the obstacles' surface: occupied cells with a free 4-neighbour (cells beyond the
        # grid's edge count as occupied, so an obstacle cut by the edge is not surface there)
        surface = occ & ~ndimage.binary_erosion(occ, border_value=1)
        distance = (
            ndimage.distance_transform_edt(~surface) * grid.resolution
            if surface.any()
            else np.full(grid.shape, np.inf)
        )
        self.distance = np.minimum(distance, self.max_distance)
        # log p per cell, computed once (AMCL precomputes its field likewise): an update is
        # then a lookup per beam end, with the same values as evaluating p there.
        self._log_p = np.ascontiguousarray(self._log_p_of(self.distance))
        self._log_p_off = float(self._log_p_of(np.array([self.max_distance]))[0])
        # cells where a beam end agrees with the map, from the uncapped distance so that a
        # skip distance above max_distance still means what it says
        self.near_obstacle = np.ascontiguousarray(distance < self.beam_skip_distance)
        self._near_bits = np.packbits(self.near_obstacle.ravel(), bitorder="little")

    def log_likelihood(
        self, poses: ArrayLike, ranges: ArrayLike, people: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Sum over the used beams of log p, for every pose.

        Parameters
        ----------
        poses
            Shape (P, 3), world frame (m, m, rad).
        ranges
            Shape (B,): the full scan, m (beams at `max_range` are skipped).
        people
            Shape (M, 2): the tracked people's positions in the robot frame (x forward,
            y left), m; beams ending within `people_margin` of one are left out. None or
            (0, 2): nobody tracked.

        Returns
        -------
        ndarray, shape (P,)
            Zeros (neutral) when no beam is left to score.
        """
        p = as_array(poses, "poses", ncols=3)
        ll, _ = self._evaluate(p, ranges, people, score=True)
        return ll

    def usable_beams(
        self,
        ranges: ArrayLike,
        people: ArrayLike | None = None,
        poses: ArrayLike | None = None,
    ) -> NDArray[np.bool_]:
        """Which of the model's beams an update with these readings scores.

        Parameters
        ----------
        ranges
            Shape (B,): the full scan, m.
        people
            Shape (M, 2), robot frame, m, or None: as in `log_likelihood`.
        poses
            Shape (P, 3), world frame, or None. Beam skipping depends on the particles:
            with `poses` (and `beam_skip` on) the result also leaves out the beams an
            update for these poses would skip; without, it counts the beams before
            skipping. Costs about half an update.

        Returns
        -------
        ndarray of bool, shape (n_beams,)
            Over the subsampled beams `beams` (scan indices): True = scored.
        """
        p = None if poses is None else as_array(poses, "poses", ncols=3)
        _, used = self._evaluate(p, ranges, people, score=False)
        return used

    def _evaluate(
        self,
        poses: NDArray[np.float64] | None,
        ranges: ArrayLike,
        people: ArrayLike | None,
        score: bool,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Log-likelihoods (P,) (empty unless `score`) and the beams used (n_beams,)."""
        scan = as_array(ranges, "ranges")
        if scan.shape != (self.scan_size,):
            raise InputError(
                f"ranges: expected the full scan of shape ({self.scan_size},), got {scan.shape}"
            )
        r = scan[self.beams]
        used = r < self.max_range - 1e-6
        if people is not None:
            xy = as_array(people, "people", ncols=2)
            if xy.shape[0]:
                # beam ends in the robot frame: the same for every particle
                ends = r[:, None] * self._beam_dirs
                gap = np.linalg.norm(ends[:, None, :] - xy[None, :, :], axis=2)
                used &= ~np.any(gap <= self.people_margin, axis=1)
        n = 0 if poses is None else poses.shape[0]
        if poses is None or not used.any() or not (score or self.beam_skip):
            return np.zeros(n if score else 0), used
        # One pass over particles x beams in the Rust core (src/lidar.rs; equal to the
        # numpy formula in the tests): numpy took 350 ms for 100,000 particles x 60 beams,
        # over the 100 ms target (benchmarks/localizer_update.py). With beam skipping, a
        # first pass counts the particles agreeing on each beam (src/lidar.rs).
        g = self.grid
        ll, kept = _core.lidar_log_likelihood(
            poses,
            r[used],
            self.beam_angles[used],
            g.origin,
            g.resolution,
            self._log_p,
            self._log_p_off,
            near=self._near_bits if self.beam_skip else None,
            skip_threshold=self.beam_skip_threshold,
            skip_error_threshold=self.beam_skip_error_threshold,
            score=score,
        )
        used[np.flatnonzero(used)[~kept]] = False
        return ll, used

    def _log_p_of(self, d: NDArray[np.float64]) -> NDArray[np.float64]:
        """log p of beam ends at distance `d` (m) from the nearest obstacle."""
        like = self.z_hit * np.exp(-(d**2) / (2 * self.sigma_hit**2)) + self.z_rand / self.max_range
        return np.log(like)

    @property
    def n_beams(self) -> int:
        """Beams the model samples from a scan (before leaving out max-range readings,
        people and skipped beams: see `usable_beams`)."""
        return int(self.beams.size)
