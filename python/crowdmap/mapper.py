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

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap import _core
from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.flowmap import (
    DEFAULT_KAPPA,
    DEFAULT_SPEED_STD,
    SPEED_STD_MIN,
    FlowMap,
    kappa_from_resultant,
)
from crowdmap.geometry import wrap_angle
from crowdmap.grid import Grid, cell_indices
from crowdmap.tracks import Tracks

#: Elbow rules `CrowdMapper` accepts for ``selection``.
SELECTIONS = ("mean", "paper", "bic")
#: Direction models `CrowdMapper` accepts for ``directions``.
DIRECTIONS = ("continuous", "8")
#: How `CrowdMapper` places a mode's direction (``mode_direction``).
MODE_DIRECTIONS = ("mean", "median")
#: Largest map `CrowdMapper.flow_map` builds, bytes of its arrays (bounds the memory).
MAX_MAP_BYTES = 2e9

_F64 = NDArray[np.float64]
#: A clustering's modes (angle, speed, weight, count) and each sample's label (its mode).
_Modes = tuple[_F64, _F64, _F64, NDArray[np.int64], NDArray[np.intp]]


@dataclass
class _Cell:
    """One cell's state: its bounded sample and its last clustering."""

    priority: NDArray[np.uint64] = field(default_factory=lambda: np.empty(0, np.uint64))
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 2)))
    time: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))  # NaN: unknown
    count: int = 0
    dirty: bool = True
    # angle, speed, weight, count, kappa, speed std
    modes: tuple[_F64, _F64, _F64, NDArray[np.int64], _F64, _F64] | None = None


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
    mode_direction
        ``"mean"`` (default): a mode's direction is that of its K-means centre, the mean
        velocity of its members; ``"median"``: the circular median of its members'
        directions. q̂ falls linearly with the angle to the direction, so the median is the
        direction with the highest mean q̂ over the members, and one odd walker cannot pull
        it; the mean can point between two flows that one mode has to cover.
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
        mixture (ignores `wss_threshold` and `min_wss_drop`).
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
        fed, without replacement). Memory is at most 24 bytes times this per cell.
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
        if not 0.0 <= float(min_wss_drop) < 1.0:
            raise InputError(f"min_wss_drop: expected a fraction in [0, 1), got {min_wss_drop!r}")
        self.min_wss_drop = float(min_wss_drop)
        if directions not in DIRECTIONS:
            raise InputError(f"directions: expected 'continuous' or '8', got {directions!r}")
        self.directions = directions
        self.min_observations = _int_at_least(min_observations, 1, "min_observations")
        if not (np.isfinite(min_speed) and min_speed >= 0):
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
        if half_life is not None and not (np.isfinite(half_life) and half_life > 0):
            raise InputError(f"half_life: expected a time > 0 s or None, got {half_life!r}")
        self.half_life = None if half_life is None else float(half_life)
        self.seed = _int_at_least(seed, 0, "seed")
        if self.seed >= 2**64:
            raise InputError(f"seed: expected an integer in [0, 2**64), got {seed!r}")
        self._reset()

    def _reset(self) -> None:
        self._cells: dict[tuple[int, int], _Cell] = {}
        # seconds watched per cell key (the same keys as `_cells`); empty: never told
        self._coverage: dict[tuple[int, int], float] = {}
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
        obs = as_array(observations, "observations", ncols=4)
        if np.any(obs[:, 2] < 0):
            raise InputError("observations: column l (distance walked) must be >= 0")
        if time is None:
            if self.half_life is not None:
                raise InputError("time: a mapper with half_life needs the observations' times")
            when = np.full(obs.shape[0], np.nan)
        else:
            when = np.broadcast_to(as_array(time, "time"), (obs.shape[0],)).astype(np.float64)
        if when.size and self.half_life is not None and np.nanmax(when) > self.time_:
            self.time_ = float(np.nanmax(when))
            for cell in self._cells.values():  # every sample aged: re-thin at clustering
                cell.dirty = True
        if source is not None and source not in self.sources_:
            self.sources_.append(source)
        index = self.n_observations_ + np.arange(obs.shape[0], dtype=np.uint64)
        self.n_observations_ += obs.shape[0]
        priority = _splitmix64(index ^ _splitmix64(np.uint64(self.seed)))

        slow = obs[:, 2] / self.dt < self.min_speed
        self.n_slow_ += int(np.count_nonzero(slow))
        rows, cols, inside = self._cell_index(obs[:, :2])
        self.n_outside_ += int(np.count_nonzero(~inside))
        obs, rows, cols = obs[inside], rows[inside], cols[inside]
        priority, slow, when = priority[inside], slow[inside], when[inside]
        if obs.shape[0] == 0:
            return self

        speed = obs[:, 2] / self.dt
        velocity = np.column_stack((speed * np.cos(obs[:, 3]), speed * np.sin(obs[:, 3])))
        # Group by cell through one int64 code per observation (np.unique on rows is slow).
        r0, c0 = rows.min(), cols.min()
        code = (rows - r0) * (cols.max() - c0 + 1) + (cols - c0)
        order = np.argsort(code, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(code[order]) != 0])
        bounds = np.r_[starts, order.size]
        cap = self.max_samples_per_cell
        for c, first in enumerate(order[starts]):
            r, q = rows[first], cols[first]
            members = order[bounds[c] : bounds[c + 1]]
            cell = self._cells.setdefault((int(r), int(q)), _Cell())
            cell.count += members.size
            members = members[~slow[members]]
            if members.size == 0:
                continue
            prio = np.concatenate((cell.priority, priority[members]))
            vel = np.concatenate((cell.velocity, velocity[members]))
            times = np.concatenate((cell.time, when[members]))
            # Bottom-k sampling: the `cap` smallest priorities are a uniform sample without
            # replacement, and the same whichever chunks the observations came in. With
            # forgetting, the keys are exponential clocks of rate 2^(t / half_life), whose
            # bottom k is a sample weighted by recency (Efraimidis and Spirakis 2006).
            keys = prio if self.half_life is None else self._time_keys(prio, times)
            pick = np.argsort(keys, kind="stable")[:cap]
            cell.priority, cell.velocity, cell.time = prio[pick], vel[pick], times[pick]
            cell.dirty = True
        return self

    def _time_keys(
        self, priority: NDArray[np.uint64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """log of an exponential clock per sample: ln(-ln u) - t ln 2 / half_life, with u
        the sample's uniform priority (smaller is kept first, newer is smaller)."""
        assert self.half_life is not None
        u = (priority.astype(np.float64) + 0.5) / 2.0**64
        return np.log(-np.log(u)) - time * (np.log(2.0) / self.half_life)

    def _kept(self, cell: _Cell) -> NDArray[np.float64]:
        """The cell's sample velocities that survive forgetting (all without it).

        A cell whose sample is full has already been drawn with the recency weights
        (`_time_keys`); thinning it again would weigh age twice. Only a cell that has kept
        every observation it saw is thinned.
        """
        if self.half_life is None or len(cell.velocity) >= self.max_samples_per_cell:
            return cell.velocity
        age = self.time_ - cell.time
        v = (_splitmix64(cell.priority).astype(np.float64) + 0.5) / 2.0**64
        return cell.velocity[v < np.exp2(-age / self.half_life)]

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
        lo = np.floor((pts.min(axis=0) - (x0, y0)) / res).astype(np.int64)
        hi = np.floor((pts.max(axis=0) - (x0, y0)) / res).astype(np.int64)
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
        self._watched = True  # even if only outside the grid: coverage is known, 0 there

    def _cell_index(
        self, xy: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        if self.grid is None or self.extent is None:  # both None or both set (__init__)
            rows, cols = cell_indices(xy, self.origin, self.resolution)
            return rows, cols, np.ones(xy.shape[0], dtype=bool)
        rows, cols, inside = self.grid.cell_of(xy)
        # The grid is rounded up to whole cells; the extent itself is what counts.
        x_min, y_min, x_max, y_max = self.extent
        within = (xy[:, 0] >= x_min) & (xy[:, 0] < x_max) & (xy[:, 1] >= y_min) & (xy[:, 1] < y_max)
        return rows, cols, inside & within

    # ---------------------------------------------------------------- the map

    def flow_map(self) -> FlowMap:
        """Cluster the cells that changed since the last call and return the whole map.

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
        if not self._cells:
            raise InputError(
                f"no observations to map (fed {self.n_observations_}, "
                f"{self.n_outside_} outside the extent)"
            )
        self._cluster_dirty()
        grid = self.grid or self._bounding_grid()
        self._check_size(grid.shape)
        rows, cols = grid.shape
        k = self.max_clusters
        angle = np.full((rows, cols, k), np.nan)
        speed = np.full((rows, cols, k), np.nan)
        weight = np.full((rows, cols, k), np.nan)
        count = np.zeros((rows, cols, k), dtype=np.int64)
        kappa = np.full((rows, cols, k), np.nan)
        speed_std = np.full((rows, cols, k), np.nan)
        cell_count = np.zeros((rows, cols), dtype=np.int64)
        r0, c0 = self._grid_offset(grid)
        for (r, c), cell in self._cells.items():
            rr, cc = r - r0, c - c0
            cell_count[rr, cc] = cell.count
            if cell.modes is not None:
                a, s, w, n, kap, sd = cell.modes
                m = a.size
                angle[rr, cc, :m], speed[rr, cc, :m], weight[rr, cc, :m] = a, s, w
                count[rr, cc, :m], kappa[rr, cc, :m], speed_std[rr, cc, :m] = n, kap, sd
        coverage = None
        if self._watched:
            coverage = np.zeros((rows, cols))
            for (r, c), seconds in self._coverage.items():
                rr, cc = r - r0, c - c0
                if 0 <= rr < rows and 0 <= cc < cols:
                    coverage[rr, cc] = seconds
        return FlowMap(
            grid, angle, speed, weight, count, cell_count, self._meta(), kappa, speed_std, coverage
        )

    def _check_size(self, shape: tuple[int, int]) -> None:
        """Refuse a map whose arrays would exceed `MAX_MAP_BYTES`, before allocating."""
        cells = shape[0] * shape[1]
        size = cells * (6 * self.max_clusters + 2) * 8  # six (K,) layers, count, coverage
        if size > MAX_MAP_BYTES:
            raise InputError(
                f"resolution (--resolution): {self.resolution:g} m cells make a "
                f"{shape[0]} x {shape[1]} map of {size / 1e9:.1f} GB, above the "
                f"{MAX_MAP_BYTES / 1e9:g} GB limit; use coarser cells or a smaller extent"
            )

    def _bounding_grid(self) -> Grid:
        # watched cells count too: a cell watched long with nobody in it is information
        keys = np.array(list(self._cells) + list(self._coverage), dtype=np.int64)
        (r0, c0), (r1, c1) = keys.min(axis=0), keys.max(axis=0)
        res = self.resolution
        x0, y0 = self.origin
        return Grid((x0 + c0 * res, y0 + r0 * res), res, (int(r1 - r0 + 1), int(c1 - c0 + 1)))

    def _grid_offset(self, grid: Grid) -> tuple[int, int]:
        """Index of `grid`'s cell (0, 0) among the mapper's cell keys."""
        if self.grid is not None:
            return 0, 0
        return (
            round((grid.origin[1] - self.origin[1]) / self.resolution),
            round((grid.origin[0] - self.origin[0]) / self.resolution),
        )

    def _cluster_dirty(self) -> None:
        dirty = [key for key, cell in self._cells.items() if cell.dirty]
        for key in dirty:
            cell = self._cells[key]
            cell.dirty = False
            cell.modes = None
        kept = {key: self._kept(self._cells[key]) for key in dirty}
        busy = [key for key in dirty if kept[key].shape[0] >= self.min_observations]
        if not busy:
            return
        samples = [kept[key] for key in busy]
        offsets = np.zeros(len(busy) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([s.shape[0] for s in samples])
        keys = np.array(busy, dtype=np.int64)
        seeds = _cell_seeds(self.seed, keys)
        _, centers, counts, mean_speed, chosen = _core.kmeans_cells(
            np.concatenate(samples),
            offsets,
            seeds,
            self.max_clusters,
            n_init=self.n_init,
            max_iter=self.max_iter,
            selection=self.selection,
            wss_threshold=self.wss_threshold,
            min_wss_drop=self.min_wss_drop,
        )
        for i, key in enumerate(busy):
            k = chosen[i]
            velocity = samples[i]
            angle, speed, weight, count, labels = _modes(
                centers[i, k - 1, :k], counts[i, k - 1, :k], mean_speed[i, k - 1, :k], velocity
            )
            if self.mode_direction == "median":
                angle = _median_directions(velocity, labels, angle)
            if self.directions == "8":
                angle, speed, weight, count, labels = _snap_to_eight(
                    angle, speed, weight, count, labels
                )
            kappa, speed_std = _spreads(velocity, labels, angle)
            self._cells[key].modes = (angle, speed, weight, count, kappa, speed_std)

    def _meta(self) -> dict[str, Any]:
        return {
            "crowdmap_mapper": {
                "resolution": self.resolution,
                "extent": None if self.extent is None else [float(v) for v in self.extent],
                "origin": list(self.origin),
                "half_life": self.half_life,
                "mode_direction": self.mode_direction,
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


def _modes(
    centers: NDArray[np.float64],
    counts: NDArray[np.int64],
    mean_speed: NDArray[np.float64],
    velocity: NDArray[np.float64],
) -> _Modes:
    """Mode arrays (angle, speed, weight, count) from one clustering, heaviest first, and
    the label (index into them) of each of the cell's sample velocities (N, 2): its
    nearest centre."""
    keep = counts > 0
    centers, counts, mean_speed = centers[keep], counts[keep], mean_speed[keep]
    angle = wrap_angle(np.arctan2(centers[:, 1], centers[:, 0]))
    weight = counts / counts.sum()
    order = np.argsort(-counts, kind="stable")
    centers = centers[order]
    d2 = np.sum((velocity[:, None, :] - centers[None, :, :]) ** 2, axis=2)
    labels = np.argmin(d2, axis=1)
    return angle[order], mean_speed[order], weight[order], counts[order], labels


def _median_directions(
    velocity: NDArray[np.float64], labels: NDArray[np.int64], angle: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Per mode, the circular median of its members' directions: the member direction
    with the smallest summed absolute angle to the others (`angle` where a mode has no
    members)."""
    direction = np.arctan2(velocity[:, 1], velocity[:, 0])
    out = angle.copy()
    for j in range(angle.size):
        a = direction[labels == j]
        if a.size:
            cost = np.abs(wrap_angle(a[:, None] - a[None, :])).sum(axis=1)
            out[j] = a[int(np.argmin(cost))]
    return out


def _spreads(
    velocity: NDArray[np.float64], labels: NDArray[np.int64], angle: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per mode: von Mises concentration of its members' directions about `angle` and the
    std of their speeds, m/s (see the module docstring)."""
    k = angle.size
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    direction = np.arctan2(velocity[:, 1], velocity[:, 0])
    n = np.bincount(labels, minlength=k).astype(np.float64)
    safe = np.maximum(n, 1.0)
    r_bar = np.bincount(labels, weights=np.cos(direction - angle[labels]), minlength=k) / safe
    kappa = np.where(n > 0, kappa_from_resultant(r_bar, n), DEFAULT_KAPPA)
    mean = np.bincount(labels, weights=speed, minlength=k) / safe
    ss = np.bincount(labels, weights=(speed - mean[labels]) ** 2, minlength=k)
    std = np.where(n > 1, np.sqrt(ss / np.maximum(n - 1, 1.0)), DEFAULT_SPEED_STD)
    return kappa, np.maximum(std, SPEED_STD_MIN)


def _snap_to_eight(
    angle: NDArray[np.float64],
    speed: NDArray[np.float64],
    weight: NDArray[np.float64],
    count: NDArray[np.int64],
    labels: NDArray[np.intp],
) -> _Modes:
    """Snap mode directions to multiples of pi/4 and merge modes that coincide (and
    relabel the sample velocities accordingly)."""
    sector = np.mod(np.round(angle / (np.pi / 4)).astype(np.int64), 8)
    out_sector, inverse = np.unique(sector, return_inverse=True)
    merged_count = np.bincount(inverse, weights=count).astype(np.int64)
    merged_speed = np.bincount(inverse, weights=speed * count) / merged_count
    merged_weight = np.bincount(inverse, weights=weight).astype(np.float64, copy=False)
    order = np.argsort(-merged_count, kind="stable")
    merged_angle = wrap_angle(out_sector * (np.pi / 4))
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return (
        merged_angle[order],
        merged_speed[order],
        merged_weight[order],
        merged_count[order],
        rank[inverse[labels]],
    )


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
