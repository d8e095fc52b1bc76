"""CrowdMapper: fuse pedestrian observations online into a crowd-flow map.

Observations [x, y, l, theta] are binned into grid cells by their start position. Each
cell keeps a bounded random sample of its movements as velocity vectors
v = (l cos theta, l sin theta) / dt (m/s) and, when asked for a map, clusters the sample
with K-means for K = 1..max_clusters and picks K with an elbow rule (the paper's
CrowdMapper). Only cells that received observations since the last `flow_map` call are
clustered again, all in one call into the Rust core.

Each mode also gets its spread, from the sample points nearest its centre (the K-means
assignment): the von Mises concentration of their directions about the mode's direction
(`crowdmap.flowmap.kappa_from_resultant` of the mean of cos(theta_i - mode angle), with
Best and Fisher's small-sample correction, capped at `crowdmap.flowmap.KAPPA_MAX`) and the
standard deviation of their speeds (ddof 1, at least `crowdmap.flowmap.SPEED_STD_MIN`).
A mode with fewer than two members has no measured spread (one direction's resultant is 1
whatever the flow's spread, and one speed has no deviation), so it gets the defaults
`crowdmap.flowmap.DEFAULT_KAPPA` and `crowdmap.flowmap.DEFAULT_SPEED_STD`, not the
largest concentration.
Both come from the same bounded sample as the modes, so they too are the same however the
observations were split into `partial_fit` chunks.

Coverage (how long each cell was watched, seconds) is accumulated separately by `watch`,
`watch_cells` and `watch_hull`: the mapper cannot tell from the observations alone where
the sensor looked and saw nobody. A mapper never told leaves coverage unknown (NaN).

Deviations from the paper, and why:

- Clustering runs on velocity vectors, not on raw (l, theta) pairs: raw angles are
  discontinuous at ±pi, so one flow heading west would split into two clusters at +pi
  and -pi, and mixing metres with radians makes the distance arbitrary.
- The default elbow rule (``selection="mean"``) compares the *mean* within-cluster sum of
  squares per observation with `wss_threshold`, (m/s)². The paper's absolute WSS summed
  over a cell (``selection="paper"``) grows with the number of observations, so busy cells
  keep splitting until `max_clusters`; held-out scores for both rules are in the README.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap import _core
from crowdmap._validation import as_array, number, positive
from crowdmap.errors import InputError
from crowdmap.flowmap import (
    DEFAULT_KAPPA,
    DEFAULT_SPEED_STD,
    MAX_MAP_BYTES,
    SPEED_STD_MIN,
    FlowMap,
    kappa_from_resultant,
)
from crowdmap.geometry import angle_difference
from crowdmap.grid import Grid, cell_indices, to_index
from crowdmap.tracks import Tracks

#: Rules `CrowdMapper` accepts for ``selection`` (the elbow rules and cross-validated q).
SELECTIONS = ("mean", "paper", "bic", "q")
#: Folds of the per-cell cross-validation of ``selection="q"``.
Q_FOLDS = 5
#: Direction models `CrowdMapper` accepts for ``directions``.
DIRECTIONS = ("continuous", "8")
#: How `CrowdMapper` places a mode's direction (``mode_direction``).
MODE_DIRECTIONS = ("mean", "median")

_F64 = NDArray[np.float64]


class CrowdMapper:
    """Build a `FlowMap` from pedestrian observations, online or in one batch.

    Parameters
    ----------
    resolution
        Cell side, metres.
    extent
        (x_min, y_min, x_max, y_max), metres. If given, the map covers this rectangle
        (rounded up to whole cells) and observations starting outside the rectangle are
        counted in `n_outside_` and not mapped. If None,
        the map covers whatever it is fed (cells are stored sparsely on a grid anchored at
        `origin`).
    borrow_neighbours
        Spatial smoothing: when the map is built, a cell without modes (fewer than
        `min_observations` clustered samples, or none) takes the modes of its busiest
        8-neighbour that has modes (the highest `cell_count`; the first of them in
        row-major order on a tie), so sparse cells borrow from their surroundings rather
        than stay empty. Its own `cell_count` and coverage are kept. Off by default: it
        raises held-out q but not NLL everywhere (the README's real-crowd results).
    mode_direction
        ``"mean"`` (default): a mode's direction is that of its K-means centre, the mean
        velocity of its members; ``"median"``: the circular median of its members'
        directions (a member's direction; of two that tie, the first in the sample). q̂
        falls linearly with the angle to the direction, so the median is the direction with
        the highest mean q̂ over the members, and one odd walker cannot pull it; the mean
        can point between two flows that one mode has to cover.
    half_life
        Exponential forgetting, s (None, the default: none). An observation of age a
        counts with weight 2^(-a / half_life) against the newest time fed: a busy cell's
        bounded sample is drawn with those weights (time-biased bottom-k sampling), and
        in a cell that has kept every observation it saw, an observation of age a is
        clustered with probability 2^(-a / half_life) (deterministic, from its seed), so
        old flows fade in busy and quiet cells alike.
        `partial_fit` then needs the observations' times. `cell_count` still counts
        every observation ever fed.
    origin
        Without `extent`: a point the grid lines pass through, (x, y) metres (default the
        world origin). ``(-0.5, -0.5)`` with 1 m cells centres the cells on integer
        coordinates, as CLiFF-maps are.
    max_clusters
        N_c, the largest number of flow modes per cell.
    selection
        Elbow rule choosing K: ``"mean"`` (default) stops at the first K whose mean
        within-cluster sum of squares per observation is below `wss_threshold`;
        ``"paper"`` applies the same test to the absolute sum (the paper's literal rule);
        ``"bic"`` minimises the Bayesian information criterion of an isotropic Gaussian
        mixture (ignores `wss_threshold` and `min_wss_drop`); ``"q"`` chooses K for what
        the map is scored on: the K whose directions give the cell's own held-out
        movements the highest mean q (`crowdmap.metrics.direction_match`, gamma = 0.5),
        by `Q_FOLDS`-fold cross-validation within the cell's sample (each fold's K-means
        is fitted on the other folds and scored with its centres' directions; ties go to
        the smaller K; ignores `wss_threshold` and `min_wss_drop`). It clusters every cell
        ``Q_FOLDS + 1`` times.
    wss_threshold
        Threshold of the elbow rule, (m/s)²; the paper's 0.5.
    min_wss_drop
        For ``"mean"`` and ``"paper"``: K is accepted only if its WSS is at least this
        fraction below the WSS of K - 1 ("drops markedly"); otherwise K - 1 is kept.
    directions
        ``"continuous"`` keeps cluster mean directions; ``"8"`` snaps them to the paper's
        eight compass directions (multiples of pi/4) and merges modes that coincide.
    min_observations
        Cells with fewer clustered observations get no modes.
    min_speed
        Observations slower than this, m/s, are counted in `n_slow_` and in their cell's
        `cell_count` but not clustered: a standing person's displacement has no meaningful
        direction. 0 clusters all.
    max_samples_per_cell
        Bound on the sample each cell keeps (a uniform random sample of everything it was
        fed, without replacement). Memory is at most 48 bytes times this per cell, plus
        about 100 bytes (room for 16 samples is allocated when a cell is first fed).
    n_init
        K-means restarts per K >= 2 (best WSS kept).
    max_iter
        Lloyd iterations per restart, at most.
    dt
        Window Δt of the observations, seconds: speed = l / dt.
    seed
        Seed of every random choice (sampling, k-means++ seeding). Same seed and same
        observations in the same order give the same map, bit for bit, however they are
        split into `partial_fit` chunks.

    Notes
    -----
    The per-cell samples live in the Rust core (`crowdmap._core.CellStore`), which
    cannot be pickled, so neither can a mapper: save its `flow_map` (`FlowMap.save`), or
    keep the observations and feed a new mapper.

    Attributes
    ----------
    n_observations_ : int
        Observations fed so far (including outside and slow ones).
    n_outside_ : int
        Observations starting outside `extent` (slow or not).
    n_slow_ : int
        Observations slower than `min_speed` (inside `extent` or not). Those inside still
        count in their cell's `cell_count`: a standing person shows the place is walkable.
    sources_ : list of str
        Data sources named in `partial_fit` calls.
    """

    def __init__(
        self,
        resolution: float = 1.0,
        extent: tuple[float, float, float, float] | None = None,
        max_clusters: int = 4,
        selection: str = "mean",
        wss_threshold: float = 0.5,
        min_wss_drop: float = 0.3,
        directions: str = "continuous",
        min_observations: int = 3,
        min_speed: float = 0.2,
        max_samples_per_cell: int = 256,
        n_init: int = 3,
        max_iter: int = 100,
        dt: float = 1.0,
        seed: int = 0,
        origin: tuple[float, float] = (0.0, 0.0),
        half_life: float | None = None,
        mode_direction: str = "mean",
        borrow_neighbours: bool = False,
    ) -> None:
        self.resolution = positive(resolution, "resolution")
        self.grid = None if extent is None else Grid.from_extent(extent, self.resolution)
        self.extent: tuple[float, float, float, float] | None = None
        if extent is not None:
            x_min, y_min, x_max, y_max = (float(v) for v in extent)
            self.extent = (x_min, y_min, x_max, y_max)
        self.max_clusters = _int_at_least(max_clusters, 1, "max_clusters")
        if self.grid is not None:
            self._check_size(self.grid.shape)
        anchor = as_array(origin, "origin").reshape(-1)
        if anchor.shape != (2,):
            raise InputError(f"origin: expected (x, y), got shape {anchor.shape}")
        if extent is not None and np.any(anchor != 0):
            raise InputError("origin: give either an extent or an origin, not both")
        # the sparse grid's anchor, reduced to within one cell of the world origin
        x0, y0 = (0.0, 0.0) if extent is not None else np.mod(anchor, self.resolution)
        self.origin = (float(x0), float(y0))
        self.max_clusters = _int_at_least(max_clusters, 1, "max_clusters")
        if selection not in SELECTIONS:
            raise InputError(
                f"selection: expected one of {', '.join(SELECTIONS)}, got {selection!r}"
            )
        self.selection = selection
        self.wss_threshold = positive(wss_threshold, "wss_threshold")
        if not 0.0 <= number(min_wss_drop, "min_wss_drop") < 1.0:
            raise InputError(f"min_wss_drop: expected a fraction in [0, 1), got {min_wss_drop!r}")
        self.min_wss_drop = float(min_wss_drop)
        if directions not in DIRECTIONS:
            raise InputError(f"directions: expected 'continuous' or '8', got {directions!r}")
        self.directions = directions
        self.min_observations = _int_at_least(min_observations, 1, "min_observations")
        if not (np.isfinite(number(min_speed, "min_speed")) and min_speed >= 0):
            raise InputError(f"min_speed: expected a speed >= 0 m/s, got {min_speed!r}")
        self.min_speed = float(min_speed)
        self.max_samples_per_cell = _int_at_least(
            max_samples_per_cell,
            max(self.min_observations, self.max_clusters),
            "max_samples_per_cell",
        )
        self.n_init = _int_at_least(n_init, 1, "n_init")
        self.max_iter = _int_at_least(max_iter, 1, "max_iter")
        self.dt = positive(dt, "dt")
        if mode_direction not in MODE_DIRECTIONS:
            raise InputError(
                f"mode_direction: expected one of {', '.join(MODE_DIRECTIONS)}, "
                f"got {mode_direction!r}"
            )
        self.mode_direction = mode_direction
        if not isinstance(borrow_neighbours, bool | np.bool_):
            raise InputError(
                f"borrow_neighbours: expected True or False, got {borrow_neighbours!r}"
            )
        self.borrow_neighbours = bool(borrow_neighbours)
        if half_life is not None and not (
            np.isfinite(number(half_life, "half_life")) and half_life > 0
        ):
            raise InputError(f"half_life: expected a time > 0 s or None, got {half_life!r}")
        self.half_life = None if half_life is None else float(half_life)
        self.seed = _int_at_least(seed, 0, "seed")
        if self.seed >= 2**64:
            raise InputError(f"seed: expected an integer in [0, 2**64), got {seed!r}")
        self._reset()

    def _reset(self) -> None:
        # per cell key (row, col): the bounded sample, the count fed, the dirty flag
        self._store = _core.CellStore(self.max_samples_per_cell, self.half_life is not None)
        # the map's layers, updated in place for the cells re-clustered (see `_layers_on`)
        self._layers: _Layers | None = None
        # seconds watched per cell key (the same keys as `_store`); empty: never told
        self._coverage: dict[tuple[int, int], float] = {}
        self._coverage_bounds: tuple[int, int, int, int] | None = None
        self._watched = False
        self.n_observations_ = 0
        self.n_outside_ = 0
        self.n_slow_ = 0
        self.sources_: list[str] = []
        self.time_ = -np.inf  # the newest observation time fed (forgetting's clock)

    # ---------------------------------------------------------------- feeding

    def fit(
        self, observations: ArrayLike, source: str | None = None, time: ArrayLike | None = None
    ) -> CrowdMapper:
        """Forget everything, then `partial_fit` all `observations` at once."""
        self._reset()
        return self.partial_fit(observations, source, time)

    def partial_fit(
        self,
        observations: ArrayLike,
        source: str | None = None,
        time: ArrayLike | None = None,
    ) -> CrowdMapper:
        """Add observations to the map's cells.

        Parameters
        ----------
        observations
            Shape (N, 4): [x, y, l, theta], world frame, metres and radians.
        source
            Optional name of where they came from, recorded in the map's metadata.
        time
            Each observation's time, s, shape (N,) or one time for all; required with
            `half_life` (for `observations_from_tracks`' windows, its ``return_time``).

        Returns
        -------
        CrowdMapper
            self.
        """
        if self.half_life is None and self._feed(observations, time):
            if source is not None and source not in self.sources_:
                self.sources_.append(source)
            return self
        obs = as_array(observations, "observations", ncols=4)
        if np.any(obs[:, 2] < 0):
            raise InputError("observations: column l (distance walked) must be >= 0")
        if time is None:
            if self.half_life is not None:
                raise InputError("time: a mapper with half_life needs the observations' times")
            when = np.full(obs.shape[0], np.nan)
        else:
            t = as_array(time, "time")
            if t.size != 1 and t.shape != (obs.shape[0],):
                raise InputError(
                    f"time: expected one time per observation, shape ({obs.shape[0]},), "
                    f"or one for all, got shape {t.shape}"
                )
            when = np.broadcast_to(t.reshape(-1) if t.size == 1 else t, (obs.shape[0],))
            when = when.astype(np.float64)
        if when.size and self.half_life is not None and np.nanmax(when) > self.time_:
            self.time_ = float(np.nanmax(when))
            self._store.mark_all_dirty()  # every sample aged: re-thin at clustering
        if source is not None and source not in self.sources_:
            self.sources_.append(source)
        index = self.n_observations_ + np.arange(obs.shape[0], dtype=np.uint64)
        self.n_observations_ += obs.shape[0]
        priority = _splitmix64(index ^ _splitmix64(np.uint64(self.seed)))

        slow = obs[:, 2] / self.dt < self.min_speed
        self.n_slow_ += int(np.count_nonzero(slow))
        rows, cols, inside = self._cell_index(obs[:, :2])
        outside = obs.shape[0] - int(np.count_nonzero(inside))
        self.n_outside_ += outside
        if outside:  # (copies of every column skipped when all are inside)
            obs, rows, cols = obs[inside], rows[inside], cols[inside]
            priority, slow, when = priority[inside], slow[inside], when[inside]
        if obs.shape[0] == 0:
            return self

        speed = obs[:, 2] / self.dt
        velocity = np.empty((obs.shape[0], 2))
        np.multiply(speed, np.cos(obs[:, 3]), out=velocity[:, 0])
        np.multiply(speed, np.sin(obs[:, 3]), out=velocity[:, 1])
        # Bottom-k sampling: each cell keeps the `cap` smallest keys, a uniform sample
        # without replacement, the same whichever chunks the observations came in. With
        # forgetting, the keys are exponential clocks of rate 2^(t / half_life), whose
        # bottom k is a sample weighted by recency (Efraimidis and Spirakis 2006).
        keys = None if self.half_life is None else self._time_keys(priority, when)
        self._store.ingest(rows, cols, priority, velocity, when, slow, keys)
        return self

    def _feed(self, observations: ArrayLike, time: ArrayLike | None) -> bool:
        """`partial_fit` without forgetting, in one call into the Rust core
        (`_core.CellStore.feed`): the same validation, counts and samples as the numpy
        path below it, which runs instead (and raises) when this returns False, having
        fed nothing: input that is not a finite (N, 4) array with every l >= 0."""
        try:
            obs = np.asarray(observations, dtype=np.float64)
        except (TypeError, ValueError):
            return False
        if obs.ndim != 2 or obs.shape[1] != 4:
            return False
        when = None
        if time is not None:
            try:
                when = np.broadcast_to(as_array(time, "time"), (obs.shape[0],))
            except (InputError, ValueError):
                return False
            when = np.ascontiguousarray(when, dtype=np.float64)
        if self.grid is None or self.extent is None:  # both None or both set (__init__)
            origin, resolution, bounds = self.origin, self.resolution, None
        else:
            n_rows, n_cols = self.grid.shape
            origin, resolution = self.grid.origin, self.grid.resolution
            bounds = (n_rows, n_cols, *self.extent)
        fed = self._store.feed(
            obs,
            self.dt,
            self.min_speed,
            self.seed,
            self.n_observations_,
            (float(origin[0]), float(origin[1])),
            resolution,
            bounds,
            when,
        )
        if fed is None:
            return False
        slow, outside = fed
        self.n_observations_ += obs.shape[0]
        self.n_slow_ += slow
        self.n_outside_ += outside
        return True

    def _time_keys(
        self, priority: NDArray[np.uint64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """log of an exponential clock per sample: ln(-ln u) - t ln 2 / half_life, with u
        the sample's uniform priority (smaller is kept first, newer is smaller)."""
        assert self.half_life is not None
        u = (priority.astype(np.float64) + 0.5) / 2.0**64
        keys: _F64 = np.log(-np.log(u)) - time * (np.log(2.0) / self.half_life)
        return keys

    def _kept(
        self,
        offsets: NDArray[np.int64],
        velocity: NDArray[np.float64],
        priority: NDArray[np.uint64],
        time: NDArray[np.float64],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The samples that survive forgetting (all without it), of cells that own
        ``velocity[offsets[c]:offsets[c + 1]]`` (m/s, (N, 2)) with their priorities and
        times (s, (N,)): the new offsets (C + 1,) and velocities (M, 2).

        A cell whose sample is full has already been drawn with the recency weights
        (`_time_keys`); thinning it again would weigh age twice. Only a cell that has kept
        every observation it saw is thinned.
        """
        if self.half_life is None:
            return offsets, velocity
        sizes = np.diff(offsets)
        full = np.repeat(sizes >= self.max_samples_per_cell, sizes)
        # exp2 (like the logs of `_time_keys`) stays numpy's: another libm's could round
        # differently in the last bit and keep a different sample
        age = self.time_ - time
        v = (_splitmix64(priority).astype(np.float64) + 0.5) / 2.0**64
        keep = full | (v < np.exp2(-age / self.half_life))
        kept = np.concatenate(([0], np.cumsum(keep, dtype=np.int64)))
        return kept[offsets], velocity[keep]

    # --------------------------------------------------------------- coverage

    def watch(self, center_xy: ArrayLike, radius: float, seconds: float) -> CrowdMapper:
        """Record that a disk was watched: a sensor at `center_xy` saw `radius` around it.

        Adds `seconds` to the coverage of every cell whose centre lies within `radius` of
        `center_xy` (inside `extent` if one was given). Occlusion is not modelled.

        Parameters
        ----------
        center_xy
            Shape (2,): the sensor's world position, m.
        radius
            Sensing range, m, >= 0.
        seconds
            How long it watched, s, >= 0.

        Returns
        -------
        CrowdMapper
            self.
        """
        c = as_array(center_xy, "center_xy").reshape(-1)
        if c.shape != (2,):
            raise InputError(f"center_xy: expected (x, y), got shape {c.shape}")
        r = _non_negative(radius, "radius", "m")
        sec = _non_negative(seconds, "seconds", "s")
        res = self.resolution
        x0, y0 = self.origin if self.grid is None else self.grid.origin
        cols = np.arange(
            np.ceil((c[0] - r - x0) / res - 0.5), np.floor((c[0] + r - x0) / res - 0.5) + 1
        )
        rows = np.arange(
            np.ceil((c[1] - r - y0) / res - 0.5), np.floor((c[1] + r - y0) / res - 0.5) + 1
        )
        rr, cc = np.meshgrid(rows.astype(np.int64), cols.astype(np.int64), indexing="ij")
        dx = x0 + (cc + 0.5) * res - c[0]
        dy = y0 + (rr + 0.5) * res - c[1]
        near = dx**2 + dy**2 <= r**2
        self._add_coverage(rr[near], cc[near], sec)
        return self

    def watch_cells(self, mask: ArrayLike, seconds: float) -> CrowdMapper:
        """Add `seconds` to the coverage of the cells where `mask` is true.

        Parameters
        ----------
        mask
            Shape (rows, cols) of the mapper's grid, bool; needs `extent`.
        seconds
            s, >= 0.
        """
        if self.grid is None:
            raise InputError("mask: watch_cells needs a mapper with an extent (a fixed grid)")
        m = np.asarray(mask)
        if m.shape != self.grid.shape or m.dtype != bool:
            raise InputError(
                f"mask: expected a bool array of shape {self.grid.shape}, got {m.dtype} {m.shape}"
            )
        sec = _non_negative(seconds, "seconds", "s")
        rows, cols = np.nonzero(m)
        self._add_coverage(rows, cols, sec)
        return self

    def watch_hull(self, points: ArrayLike, seconds: float) -> CrowdMapper:
        """Add `seconds` to every cell whose centre lies in the convex hull of `points`.

        For a fixed camera's recording: the hull of every position tracked in it stands
        for its field of view, watched for the recording's duration. Degenerate hulls
        (fewer than 3 points, or all on a line) cover the cells containing the points.

        Parameters
        ----------
        points
            Shape (N, 2), world positions, m.
        seconds
            s, >= 0.
        """
        from scipy.spatial import Delaunay, QhullError

        pts = as_array(points, "points", ncols=2)
        sec = _non_negative(seconds, "seconds", "s")
        if pts.shape[0] == 0:
            return self
        res = self.resolution
        x0, y0 = self.origin if self.grid is None else self.grid.origin
        # a far-off point casts without overflow, then is refused by the size check
        lo = to_index(np.floor((pts.min(axis=0) - (x0, y0)) / res))
        hi = to_index(np.floor((pts.max(axis=0) - (x0, y0)) / res))
        self._check_size((int(hi[1] - lo[1] + 1), int(hi[0] - lo[0] + 1)))
        rr, cc = np.meshgrid(
            np.arange(lo[1], hi[1] + 1), np.arange(lo[0], hi[0] + 1), indexing="ij"
        )
        centres = np.column_stack((x0 + (cc.ravel() + 0.5) * res, y0 + (rr.ravel() + 0.5) * res))
        try:
            inside = Delaunay(pts).find_simplex(centres) >= 0
            rows, cols = rr.ravel()[inside], cc.ravel()[inside]
        except QhullError:
            rows, cols = cell_indices(pts, (x0, y0), res)
            keys = np.unique(np.column_stack((rows, cols)), axis=0)
            rows, cols = keys[:, 0], keys[:, 1]
        self._add_coverage(rows, cols, sec)
        return self

    def _add_coverage(
        self, rows: NDArray[np.int64], cols: NDArray[np.int64], seconds: float
    ) -> None:
        if self.grid is not None:
            ok = (
                (rows >= 0)
                & (rows < self.grid.shape[0])
                & (cols >= 0)
                & (cols < self.grid.shape[1])
            )
            rows, cols = rows[ok], cols[ok]
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            self._coverage[(r, c)] = self._coverage.get((r, c), 0.0) + seconds
        if rows.size:
            box = (int(rows.min()), int(cols.min()), int(rows.max()), int(cols.max()))
            self._coverage_bounds = _union(self._coverage_bounds, box)
        self._watched = True  # even if only outside the grid: coverage is known, 0 there

    def _cell_index(
        self, xy: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        if self.grid is None or self.extent is None:  # both None or both set (__init__)
            rows, cols = cell_indices(xy, self.origin, self.resolution)
            return rows, cols, np.ones(xy.shape[0], dtype=bool)
        # `Grid.cell_of`'s lookup; the indices of points outside are left as they come
        rows, cols = cell_indices(xy, self.grid.origin, self.grid.resolution)
        n_rows, n_cols = self.grid.shape
        inside = (rows >= 0) & (rows < n_rows) & (cols >= 0) & (cols < n_cols)
        # The grid is rounded up to whole cells; the extent itself is what counts.
        x_min, y_min, x_max, y_max = self.extent
        within = (xy[:, 0] >= x_min) & (xy[:, 0] < x_max) & (xy[:, 1] >= y_min) & (xy[:, 1] < y_max)
        return rows, cols, inside & within

    # ---------------------------------------------------------------- the map

    def flow_map(self, copy: bool = True) -> FlowMap:
        """Cluster the cells that changed since the last call and return the whole map.

        Parameters
        ----------
        copy
            True (default): the map is the mapper's own copy, unchanged by whatever the
            mapper is fed later. False: its layers are read-only views of the mapper's,
            which the next `flow_map` call updates in place (only the cells that changed
            are written), for a loop that replaces its map at every update; a grid that
            grows, or `borrow_neighbours`, still gives new arrays.

        Returns
        -------
        FlowMap
            On `extent`'s grid if given, else on the smallest grid covering every cell that
            received an observation.

        Raises
        ------
        InputError
            If no observation has landed in any cell yet.
        """
        if len(self._store) == 0:
            raise InputError(
                f"no observations to map (fed {self.n_observations_}, "
                f"{self.n_outside_} outside the extent)"
            )
        grid = self.grid or self._bounding_grid()
        self._check_size(grid.shape)
        layers = self._layers_on(grid)
        self._cluster_dirty(layers)
        keys, counts = self._store.take_counts()
        layers.cell_count[keys[:, 0] - layers.row0, keys[:, 1] - layers.col0] = counts
        rows, cols = grid.shape
        coverage = np.full((rows, cols), np.nan)  # unknown unless told
        if self._watched:
            coverage[:] = 0.0
            for (r, c), seconds in self._coverage.items():
                rr, cc = r - layers.row0, c - layers.col0
                if 0 <= rr < rows and 0 <= cc < cols:
                    coverage[rr, cc] = seconds
        # Copies unless asked not to: the map returned must not change when the mapper is
        # fed more. The layers hold what FlowMap's checks ensure, so they are skipped
        # (see `_Layers`).
        modes: list[Any] = [layers.angle, layers.speed, layers.weight, layers.count]
        modes += [layers.kappa, layers.speed_std, layers.cell_count]
        if self.borrow_neighbours:
            modes = [*_borrowed(modes[:6], layers.cell_count), modes[6]]
        angle, speed, weight, count, kappa, speed_std, cell_count = (
            m.copy() if copy else _read_only(m) for m in modes
        )
        coverage.flags.writeable = copy  # new at every call; read-only like the rest
        return FlowMap._trusted(
            grid,
            angle,
            speed,
            weight,
            count,
            cell_count,
            self._meta(),
            kappa,
            speed_std,
            coverage,
        )

    def _check_size(self, shape: tuple[int, int]) -> None:
        """Refuse a map whose arrays would exceed `MAX_MAP_BYTES`, before allocating."""
        cells = shape[0] * shape[1]
        size = cells * (6 * self.max_clusters + 2) * 8  # six (K,) layers, count, coverage
        if size > MAX_MAP_BYTES:
            span = (
                ""
                if self.extent is not None
                else f" (the observations span {shape[1] * self.resolution:.3g} x "
                f"{shape[0] * self.resolution:.3g} m; a position far from the others may be "
                "an error in the data)"
            )
            raise InputError(
                f"resolution (--resolution): {self.resolution:g} m cells make a "
                f"{shape[0]} x {shape[1]} map of {size / 1e9:.3g} GB{span}, above the "
                f"{MAX_MAP_BYTES / 1e9:g} GB limit; use coarser cells or a smaller extent"
            )

    def _bounding_grid(self) -> Grid:
        # watched cells count too: a cell watched long with nobody in it is information
        r0, c0, r1, c1 = _union(self._store.bounds, self._coverage_bounds)
        res = self.resolution
        x0, y0 = self.origin
        shape = (int(r1 - r0 + 1), int(c1 - c0 + 1))
        self._check_size(shape)  # before a grid of that size is made
        return Grid((x0 + c0 * res, y0 + r0 * res), res, shape)

    def _layers_on(self, grid: Grid) -> _Layers:
        """The map's layers on `grid`: those kept from the last call, moved onto a larger
        grid if the map grew (a sparse mapper's grid only grows)."""
        r0, c0 = self._grid_offset(grid)
        old = self._layers
        if old is not None and (old.row0, old.col0, old.angle.shape[:2]) == (r0, c0, grid.shape):
            return old
        new = _Layers.empty(grid.shape, self.max_clusters, r0, c0)
        if old is not None:
            rr, cc = old.row0 - r0, old.col0 - c0
            h, w = old.angle.shape[:2]
            for name in _Layers.NAMES:
                getattr(new, name)[rr : rr + h, cc : cc + w] = getattr(old, name)
        self._layers = new
        return new

    def _grid_offset(self, grid: Grid) -> tuple[int, int]:
        """Index of `grid`'s cell (0, 0) among the mapper's cell keys."""
        if self.grid is not None:
            return 0, 0
        return (
            round((grid.origin[1] - self.origin[1]) / self.resolution),
            round((grid.origin[0] - self.origin[0]) / self.resolution),
        )

    def _cluster_dirty(self, layers: _Layers) -> None:
        """Cluster the cells fed (or aged) since the last call and write their modes into
        `layers` (cells left with fewer than `min_observations` samples get none).

        Without forgetting and with a rule-based K, the Rust core does it all in one call
        (`CellStore.recluster`); forgetting thins the samples and ``selection="q"``
        cross-validates K here first, so those take the samples out."""
        if self.half_life is None and self.selection != "q":
            self._store.recluster(
                layers.angle,
                layers.speed,
                layers.weight,
                layers.count,
                layers.kappa,
                layers.speed_std,
                layers.row0,
                layers.col0,
                self.seed,
                self.n_init,
                self.max_iter,
                self.selection,
                self.wss_threshold,
                self.min_wss_drop,
                self.min_observations,
                self.mode_direction == "median",
                self.directions == "8",
                DEFAULT_SPEED_STD,
                SPEED_STD_MIN,
                DEFAULT_KAPPA,
            )
        else:
            self._cluster_taken(layers)

    def _cluster_taken(self, layers: _Layers) -> None:
        """`_cluster_dirty` with the samples taken out of the store: every setting."""
        keys, offsets, velocity, priority, time = self._store.take_dirty()
        if keys.shape[0] == 0:
            return
        offsets, velocity = self._kept(offsets, velocity, priority, time)
        sizes = np.diff(offsets)
        busy = sizes >= self.min_observations
        if not np.all(busy):  # the busy cells' every slot is written below
            layers.clear(keys[~busy, 0] - layers.row0, keys[~busy, 1] - layers.col0)
        if not np.any(busy):
            return
        keys, sizes = keys[busy], sizes[busy]
        take = np.repeat(busy, np.diff(offsets))
        velocity = np.ascontiguousarray(velocity[take])
        offsets = np.concatenate(([0], np.cumsum(sizes)))
        seeds = _cell_seeds(self.seed, keys)
        by_q = self.selection == "q"
        _, centers, counts, mean_speed, chosen = _core.kmeans_cells(
            velocity,
            offsets,
            seeds,
            self.max_clusters,
            n_init=self.n_init,
            max_iter=self.max_iter,
            selection=None if by_q else self.selection,
            wss_threshold=self.wss_threshold,
            min_wss_drop=self.min_wss_drop,
        )
        if by_q:
            chosen = np.minimum(self._k_by_held_out_q(velocity, offsets, seeds), chosen)
        cells = np.arange(keys.shape[0])
        _, angle, speed, weight, count, members, resultant, speed_std = _core.cell_modes(
            velocity,
            offsets,
            centers[cells, chosen - 1],
            counts[cells, chosen - 1],
            mean_speed[cells, chosen - 1],
            median=self.mode_direction == "median",
            eight=self.directions == "8",
            default_speed_std=DEFAULT_SPEED_STD,
            min_speed_std=SPEED_STD_MIN,
        )
        present = count > 0
        kappa = np.where(members >= 2, kappa_from_resultant(resultant, members), DEFAULT_KAPPA)
        kappa[~present] = np.nan
        rows, cols = keys[:, 0] - layers.row0, keys[:, 1] - layers.col0
        layers.write(rows, cols, angle, speed, weight, count, kappa, speed_std)

    def _k_by_held_out_q(
        self, velocity: _F64, offsets: NDArray[np.int64], seeds: NDArray[np.uint64]
    ) -> NDArray[np.int64]:
        """The K of ``selection="q"`` per cell (see the class docstring).

        Parameters
        ----------
        velocity
            Shape (N, 2), m/s: the cells' samples, cell c owning
            ``velocity[offsets[c]:offsets[c + 1]]``.
        offsets
            Shape (C + 1,).
        seeds
            Shape (C,): the cells' seeds (each fold's K-means and fold assignment derive
            from them).

        Returns
        -------
        ndarray of int64, shape (C,)
            In 1..max_clusters.
        """
        sizes = np.diff(offsets)
        cell = np.repeat(np.arange(sizes.size), sizes)
        # fold of each point: its rank in its cell's order of a seeded hash of its value
        # (not of its place in the sample), modulo Q_FOLDS
        bits = np.ascontiguousarray(velocity).view(np.uint64)
        key = _splitmix64(np.repeat(seeds, sizes) ^ bits[:, 0] ^ _splitmix64(bits[:, 1]))
        order = np.lexsort((key, cell))
        rank = np.empty(cell.size, dtype=np.int64)
        rank[order] = np.arange(cell.size) - np.repeat(offsets[:-1], sizes)
        fold = rank % Q_FOLDS
        k_max = self.max_clusters
        total = np.zeros((sizes.size, k_max))  # held-out q summed per cell and K
        direction = np.arctan2(velocity[:, 1], velocity[:, 0])
        penalty = 1.0 + 0.5 * np.arange(k_max)  # q's 1 + (K - 1) gamma
        for f in range(Q_FOLDS):
            held = fold == f
            train_sizes = np.bincount(cell[~held], minlength=sizes.size)
            _, centers, _, _, _ = _core.kmeans_cells(
                np.ascontiguousarray(velocity[~held]),
                np.concatenate(([0], np.cumsum(train_sizes))),
                _splitmix64(seeds ^ np.uint64(f + 1)),
                k_max,
                n_init=self.n_init,
                max_iter=self.max_iter,
                selection=None,
            )
            angles = np.arctan2(centers[..., 1], centers[..., 0])  # (C, K, K), NaN absent
            diff = angle_difference(direction[held, None, None], angles[cell[held]])
            theta_m = np.where(np.isnan(diff), np.inf, diff).min(axis=2)  # (H, K)
            q = (np.pi - np.minimum(theta_m, np.pi)) / np.pi / penalty
            q[np.isinf(theta_m)] = -np.inf  # K above the fold's training points
            np.add.at(total, cell[held], q)
        total[np.isnan(total)] = -np.inf
        best: NDArray[np.int64] = (np.argmax(total, axis=1) + 1).astype(np.int64)
        return best

    def _meta(self) -> dict[str, Any]:
        return {
            "crowdmap_mapper": {
                "resolution": self.resolution,
                "extent": None if self.extent is None else [float(v) for v in self.extent],
                "origin": list(self.origin),
                "half_life": self.half_life,
                "mode_direction": self.mode_direction,
                "borrow_neighbours": self.borrow_neighbours,
                "max_clusters": self.max_clusters,
                "selection": self.selection,
                "wss_threshold": self.wss_threshold,
                "min_wss_drop": self.min_wss_drop,
                "directions": self.directions,
                "min_observations": self.min_observations,
                "min_speed": self.min_speed,
                "max_samples_per_cell": self.max_samples_per_cell,
                "n_init": self.n_init,
                "max_iter": self.max_iter,
                "dt": self.dt,
                "seed": self.seed,
            },
            "sources": list(self.sources_),
            "n_observations": self.n_observations_,
            "n_outside": self.n_outside_,
            "n_slow": self.n_slow_,
        }


def watch_recording(mapper: CrowdMapper, tracks: Tracks, until: float | None = None) -> None:
    """Add a fixed camera's recording to `mapper`'s coverage: its field of view, taken as
    the convex hull of every position tracked in it, watched for its duration.

    Parameters
    ----------
    mapper
        Gets `CrowdMapper.watch_hull`.
    tracks
        The recording.
    until
        Only the part before this time, s in the times of `tracks` (as
        `crowdmap.observations.observations_from_tracks`'s ``until``); None: all of it.
    """
    if len(tracks) == 0:
        return
    t0 = float(tracks.t.min())
    end = float(tracks.t.max()) if until is None else min(float(tracks.t.max()), float(until))
    seen = tracks.t <= end
    mapper.watch_hull(tracks.xy[seen], max(end - t0, 0.0))


def select_k(
    wss: ArrayLike,
    n: ArrayLike,
    selection: str = "mean",
    wss_threshold: float = 0.5,
    min_wss_drop: float = 0.3,
) -> NDArray[np.int64]:
    """Choose the number of clusters per cell with an elbow rule, from precomputed WSS.

    This is the rule `CrowdMapper` applies inside the Rust core while it clusters (where it
    stops at the chosen K); use it to apply the same rule to WSS values found elsewhere.

    Parameters
    ----------
    wss
        Shape (C, max_k): within-cluster sum of squares of the best K-means for
        K = 1..max_k, (m/s)²; entries beyond a cell's number of observations are ignored,
        all others must be present.
    n
        Shape (C,): observations per cell, >= 1.
    selection, wss_threshold, min_wss_drop
        As in `CrowdMapper`.

    Returns
    -------
    ndarray of int64, shape (C,)
        The chosen K per cell, in 1..min(max_k, n).
    """
    if selection not in SELECTIONS:
        raise InputError(f"selection: expected one of {', '.join(SELECTIONS)}, got {selection!r}")
    w = np.ascontiguousarray(wss, dtype=np.float64)
    if w.ndim != 2:
        raise InputError(f"wss: expected shape (C, max_k), got {w.shape}")
    counts = np.ascontiguousarray(n, dtype=np.int64)
    return _core.select_k(w, counts, selection, float(wss_threshold), float(min_wss_drop))


@dataclass
class _Layers:
    """The map's arrays on a grid whose cell (0, 0) has the mapper's key (row0, col0).

    They hold what `FlowMap`'s constructor would make of them: every float layer is NaN
    exactly where a mode is absent (count 0), and the modes come from `_core.cell_modes`
    or its one-pass twin `_core.CellStore.recluster` (angles in (-pi, pi], finite
    spreads).
    """

    NAMES: ClassVar[tuple[str, ...]] = (
        "angle",
        "speed",
        "weight",
        "count",
        "kappa",
        "speed_std",
        "cell_count",
    )
    angle: _F64  # (rows, cols, K), rad, NaN where a mode is absent; likewise the next
    speed: _F64  # m/s
    weight: _F64
    count: NDArray[np.int64]  # 0 where absent
    kappa: _F64
    speed_std: _F64  # m/s
    cell_count: NDArray[np.int64]  # (rows, cols)
    row0: int
    col0: int

    @classmethod
    def empty(cls, shape: tuple[int, int], k: int, row0: int, col0: int) -> _Layers:
        """Layers without modes or counts, shape (rows, cols, k)."""
        size = (*shape, k)
        return cls(
            angle=np.full(size, np.nan),
            speed=np.full(size, np.nan),
            weight=np.full(size, np.nan),
            count=np.zeros(size, dtype=np.int64),
            kappa=np.full(size, np.nan),
            speed_std=np.full(size, np.nan),
            cell_count=np.zeros(shape, dtype=np.int64),
            row0=row0,
            col0=col0,
        )

    def clear(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        """Remove the modes of the cells at grid indices (rows, cols), shapes (C,)."""
        for layer in (self.angle, self.speed, self.weight, self.kappa, self.speed_std):
            layer[rows, cols] = np.nan
        self.count[rows, cols] = 0

    def write(
        self,
        rows: NDArray[np.int64],
        cols: NDArray[np.int64],
        *layers: NDArray[Any],
    ) -> None:
        """Write the cells at grid indices (rows, cols) (shapes (C,)): their angle, speed,
        weight, count, kappa and speed_std, each (C, K), NaN (0 for counts) past a cell's
        modes."""
        for name, values in zip(_Layers.NAMES[:6], layers, strict=True):
            getattr(self, name)[rows, cols] = values


def _read_only(a: NDArray[Any]) -> NDArray[Any]:
    """A read-only view of `a` (which stays writable to its owner)."""
    view = a.view()
    view.flags.writeable = False
    return view


def _union(
    a: tuple[int, int, int, int] | None, b: tuple[int, int, int, int] | None
) -> tuple[int, int, int, int]:
    """The smallest (row_min, col_min, row_max, col_max) box holding boxes `a` and `b`
    (at least one given)."""
    if a is None or b is None:
        box = a or b
        assert box is not None
        return box
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def borrow_from_neighbours(flow_map: FlowMap) -> FlowMap:
    """`flow_map` with every cell without modes given the modes of its busiest 8-neighbour
    that has modes (the spatial smoothing of `CrowdMapper`'s ``borrow_neighbours``, for
    any map, such as a baseline's).

    Parameters
    ----------
    flow_map
        Any map; its spreads (`FlowMap.mode_kappa`, `FlowMap.mode_speed_std`) are
        borrowed with the modes when present.

    Returns
    -------
    FlowMap
        A new map on the same grid; cell counts, coverage and metadata unchanged.
    """
    fm = flow_map
    shape = fm.mode_angle.shape
    spreads = [
        np.full(shape, np.nan) if a is None else a for a in (fm.mode_kappa, fm.mode_speed_std)
    ]
    layers = [fm.mode_angle, fm.mode_speed, fm.mode_weight, fm.mode_count, *spreads]
    angle, speed, weight, count, kappa, speed_std = _borrowed(layers, fm.cell_count)
    return replace(
        fm,
        mode_angle=angle,
        mode_speed=speed,
        mode_weight=weight,
        mode_count=count,
        mode_kappa=None if fm.mode_kappa is None else kappa,
        mode_speed_std=None if fm.mode_speed_std is None else speed_std,
    )


def _borrowed(modes: list[Any], cell_count: NDArray[np.int64]) -> list[Any]:
    """The mode layers (each (rows, cols, K)) with every cell without modes given those
    of its busiest 8-neighbour with modes (see `CrowdMapper`'s ``borrow_neighbours``);
    new arrays, the inputs are not changed."""
    rows, cols = cell_count.shape
    has = ~np.isnan(modes[0][..., 0])  # a first direction: the cell has modes (as n_modes)
    best = np.full((rows, cols), -1, dtype=np.int64)
    source = np.zeros((rows, cols, 2), dtype=np.int64)
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    for dr, dc in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
        rr, cc = r + dr, c + dc
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        rr, cc = np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)
        count = np.where(inside & has[rr, cc] & ~has, cell_count[rr, cc], -1)
        better = count > best
        best[better] = count[better]
        source[better] = np.stack((rr[better], cc[better]), axis=-1)
    take = best >= 0
    out = [m.copy() for m in modes]
    for layer, original in zip(out, modes, strict=True):
        layer[take] = original[source[take, 0], source[take, 1]]
    return out


def _splitmix64(x: NDArray[np.uint64] | np.uint64) -> NDArray[np.uint64]:
    """SplitMix64 finaliser: a well-mixed 64-bit hash of each input (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def _cell_seeds(seed: int, keys: NDArray[np.int64]) -> NDArray[np.uint64]:
    """A generator seed per cell from the mapper seed and the cell's (row, col)."""
    r = _splitmix64(keys[:, 0].astype(np.uint64) ^ _splitmix64(np.uint64(seed)))
    return _splitmix64(r ^ keys[:, 1].astype(np.uint64))


def _non_negative(value: float, name: str, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number >= 0 {unit}, got {value!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise InputError(f"{name}: expected a number >= 0 {unit}, got {value!r}")
    return v


def _int_at_least(value: int, low: int, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or int(value) < low:
        raise InputError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)
