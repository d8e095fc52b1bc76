"""Typed stub of the compiled module `crowdmap._core` (Rust, see src/)."""

from typing import Self, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CellStore",
    "DStarLite",
    "__version__",
    "astar_cells",
    "astar_moves",
    "cell_modes",
    "flow_group_count",
    "flow_log_likelihood",
    "flow_mixture_log_likelihood",
    "kmeans_cells",
    "lidar_log_likelihood",
    "select_k",
]

__version__: str

def kmeans_cells(
    points: NDArray[np.float64],
    offsets: NDArray[np.int64],
    seeds: NDArray[np.uint64],
    max_k: int,
    n_init: int = 3,
    max_iter: int = 100,
    selection: str | None = None,
    wss_threshold: float = 0.5,
    min_wss_drop: float = 0.3,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.int64],
]:
    """Cluster many cells' 2-D points with K-means for K = 1, 2, ... and choose K, in parallel.

    Cell ``c`` owns ``points[offsets[c]:offsets[c + 1]]``. For K >= 2, each of ``n_init``
    restarts seeds with k-means++ and runs at most ``max_iter`` Lloyd iterations; the
    restart with the lowest within-cluster sum of squares (WSS) is kept. Each cell draws
    from its own generator seeded with ``seeds[c]``, so a cell's result does not depend on
    the other cells in the batch or on thread scheduling.

    K grows from 1 until the elbow rule ``selection`` settles (see `select_k`): ``"mean"``
    and ``"paper"`` stop at the first K they accept, ``"bic"`` needs every K, and ``None``
    computes every K and reports the largest.

    Parameters
    ----------
    points
        Shape (N, 2).
    offsets
        Shape (C + 1,), starting at 0, non-decreasing, ending at N.
    seeds
        Shape (C,), one generator seed per cell.
    max_k
        Largest K, >= 1.
    n_init, max_iter
        Restarts per K and Lloyd iterations per restart, >= 1.
    selection, wss_threshold, min_wss_drop
        The elbow rule, as in `select_k`.

    Returns
    -------
    wss : shape (C, max_k)
        WSS for K = 1..max_k (index K - 1); NaN where K exceeds the cell's number of points
        or the rule stopped before reaching it.
    centers : shape (C, max_k, max_k, 2)
        ``centers[c, K - 1, j]`` is cluster j's centre for K clusters; NaN for j >= K.
    counts : shape (C, max_k, max_k), int64
        Points per cluster, likewise; clusters are ordered by decreasing count.
    mean_norm : shape (C, max_k, max_k)
        Mean Euclidean norm of each cluster's points (for velocity vectors: mean speed).
    k : shape (C,), int64
        The chosen K per cell (0 for a cell without points).

    Raises
    ------
    ValueError
        If shapes or offsets are inconsistent, a count parameter is 0 or a rule parameter
        is out of range.
    """

def cell_modes(
    points: NDArray[np.float64],
    offsets: NDArray[np.int64],
    centers: NDArray[np.float64],
    counts: NDArray[np.int64],
    mean_speed: NDArray[np.float64],
    median: bool = False,
    eight: bool = False,
    default_speed_std: float = 0.3,
    min_speed_std: float = 0.05,
) -> tuple[
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """Each cell's flow modes from its chosen clustering, in parallel.

    Cell ``c`` owns the velocities ``points[offsets[c]:offsets[c + 1]]`` ((N, 2) m/s;
    ``offsets`` (C + 1,) from 0 to N, increasing: no cell is empty) and the clusters
    ``centers[c]`` ((C, K, 2) m/s), ``counts[c]`` ((C, K), members, largest first, at
    least one positive) and ``mean_speed[c]`` ((C, K) m/s); clusters with count 0 are
    skipped. Each point is labelled with its nearest centre (squared distances as numpy's
    ``(x - cx) ** 2 + (y - cy) ** 2``, the first centre on a tie). A mode's direction is its
    centre's, or with ``median`` the circular median of its members' directions (the member
    direction with the smallest summed absolute angle to the others, the first in sample
    order among those within 1e-9 rad of it, such as the two middle ones of an even
    number); with ``eight`` the
    directions are snapped to multiples of pi/4 (halves to even, as ``np.round``) and the
    modes on one direction merged (counts and weights summed, speeds count-weighted),
    heaviest first, ties by direction.

    Returns, per cell, modes heaviest first, NaN (0 for counts) past a cell's ``n``: ``n``
    (C,); then (C, K) each: direction (rad, (-pi, pi]), speed (m/s), weight (share of the
    cell's clustered samples), count (as clustered), members (points labelled with the
    mode), resultant (mean cos of member direction minus mode direction; 0 without
    members) and speed std (ddof 1; ``default_speed_std`` below 2 members; at least
    ``min_speed_std``), m/s. ValueError on inconsistent shapes.
    """

def select_k(
    wss: NDArray[np.float64],
    n: NDArray[np.int64],
    selection: str | None = "mean",
    wss_threshold: float = 0.5,
    min_wss_drop: float = 0.3,
) -> NDArray[np.int64]:
    """Apply an elbow rule to precomputed WSS values, shape (C, max_k), for cells of n points.

    ``"mean"``: the first K whose WSS / n is below ``wss_threshold``; ``"paper"``: the same
    on the absolute WSS. For both, K >= 2 whose score is not at least ``min_wss_drop``
    below that of K - 1 is rejected and K - 1 kept. ``"bic"``: the K minimising
    2n ln(max(WSS / 2n, 1e-4)) + 3K ln n. ``None``: the largest K. K never exceeds n.

    Returns
    -------
    ndarray of int64, shape (C,)
    """

def flow_log_likelihood(
    poses: NDArray[np.float64],
    observations: NDArray[np.float64],
    origin: tuple[float, float],
    resolution: float,
    mode_angle: NDArray[np.float64],
    scale: NDArray[np.float64],
    floor: float,
    empty: float,
    log_tiny: float,
) -> NDArray[np.float64]:
    """Flow-matching log-likelihood per particle, shape (P,), in parallel over particles
    for large inputs.

    ``poses`` (P, 3) world frame; ``observations`` (M, 4) [x, y, l, theta] robot frame;
    the map as ``origin``, ``resolution``, ``mode_angle`` (R, C, K, NaN where absent) and
    ``scale`` (R, C), the factor turning pi - (angle to the nearest mode) into the score s
    (1 / (pi expected) for the calibrated score, 1 / (pi (1 + (n - 1) gamma)) for the
    paper's; any finite value where the cell is empty). Each observation scores s,
    ``empty`` off the map or in an empty cell, and adds max(log(floor + (1 - floor) s),
    log_tiny). Cell lookup matches `crowdmap.grid.Grid.cell_of`. The model is documented
    in `crowdmap.localization.flow_model`.
    """

def flow_mixture_log_likelihood(
    poses: NDArray[np.float64],
    observations: NDArray[np.float64],
    neg_log_ref: NDArray[np.float64],
    origin: tuple[float, float],
    resolution: float,
    modes: NDArray[np.float64],
    n_modes: NDArray[np.int64],
    presence: NDArray[np.float64],
    eps: float,
    unwatched: float = 0.0,
) -> NDArray[np.float64]:
    """Untempered mixture-model log-likelihood ratio per particle, shape (P,), in
    parallel over particles for large inputs.

    ``poses`` (P, 3) world frame; ``observations`` (M, 4) [x, y, l, theta] robot frame;
    ``neg_log_ref`` (M,): -log p_ref of each observation, NaN to score it by presence
    only. The map: ``origin``, ``resolution``; ``modes`` (R, C, K, 6), per mode
    [cos mu, sin mu, kappa, a, s, b] (see src/flow.rs ``MODE_WIDTH``), the first
    ``n_modes`` (R, C) of each cell used; ``presence`` (R, C) = (1 - eps) rho, negative
    where never watched. Each observation with world start in cell c and world direction
    phi adds log(presence_c * sum_k exp(a_k + kappa_k cos(phi - mu_k) - b_k (l - s_k)^2
    + neg_log_ref) + eps) (the sum is 1 for a cell without modes or a presence-only
    observation), ``unwatched`` (a log-ratio in [log eps, 0]; ValueError otherwise) off
    the grid or where presence < 0. Cell lookup matches
    `crowdmap.grid.Grid.cell_of`. The model is documented in
    `crowdmap.localization.flow_model`.
    """

def flow_group_count(observations: NDArray[np.float64], radius: float, speed: float) -> int:
    """Single-linkage groups of movements ``observations`` (M, 4) [x, y, l, theta]: two
    are linked when their starts are within ``radius`` (m) and their velocities
    (l cos theta, l sin theta) within ``speed`` (m/s). Returns the number of groups
    (0 for M = 0)."""

def lidar_log_likelihood(
    poses: NDArray[np.float64],
    ranges: NDArray[np.float64],
    angles: NDArray[np.float64],
    origin: tuple[float, float],
    resolution: float,
    log_p: NDArray[np.float64],
    log_p_off: float,
    near: NDArray[np.uint8] | None = None,
    skip_threshold: float = 0.3,
    skip_error_threshold: float = 0.9,
    score: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Likelihood-field log-likelihood per particle, shape (P,), and which beams it used,
    shape (B,); in parallel over particles for large inputs.

    ``poses`` (P, 3) world frame; ``ranges`` (B,) m and ``angles`` (B,) rad robot frame,
    the candidate beams; ``log_p`` (R, C) log p of a beam ending in each cell of the grid at
    ``origin`` with ``resolution`` (lookup as `crowdmap.grid.Grid.cell_of`), ``log_p_off``
    off the grid. Sums log p over the used beams as numpy does, so the result equals
    `crowdmap.localization.lidar_model.LikelihoodFieldModel`'s numpy formula bit for bit.

    With ``near`` (one bit per cell of ``log_p``, row-major, as
    ``np.packbits(near.ravel(), bitorder="little")``; set = the cell is within the skip
    distance of an obstacle), nav2-style beam skipping: a beam is used when at least
    ``skip_threshold`` of the particles end it in a ``near`` cell (off the grid: not
    near), unless more than ``skip_error_threshold`` of the beams would be skipped, when
    all are used (both in [0, 1]; ValueError otherwise). Without ``near`` every beam is
    used. With no beam used the log-likelihoods are zeros; with ``score`` False they are
    empty (only the mask).
    """

def astar_moves(
    costs: NDArray[np.float64],
    start: tuple[int, int],
    goal: tuple[int, int],
    h_scale: float,
) -> tuple[NDArray[np.int64], float] | None:
    """A* on an 8-connected grid with per-move costs.

    Parameters
    ----------
    costs
        Shape (H, W, 8): cost of the move out of cell (r, c) in direction d, with the
        (row, col) offsets (-1,-1), (-1,0), (-1,1), (0,-1), (0,1), (1,-1), (1,0), (1,1);
        >= 0, ``inf`` = forbidden (NaN or negative raise ValueError). Moves leaving the
        grid are ignored.
    start, goal
        (row, col) on the grid (ValueError otherwise).
    h_scale
        The heuristic is ``h_scale`` x octile distance in cells (>= 0, finite).

    Returns
    -------
    (path (N, 2) int64 of (row, col) from start to goal, total cost), or None if the goal
    is unreachable.
    """

def astar_cells(
    weights: NDArray[np.float32],
    start: tuple[int, int],
    goal: tuple[int, int],
    allow_diagonal: bool,
) -> tuple[NDArray[np.int64], float] | None:
    """A* with pyastar2d's semantics: entering cell v costs ``weights[v]`` (>= 1, ``inf``
    blocks) whatever the move; Chebyshev heuristic when 8-connected, Manhattan when
    4-connected. Returns (path, cost) or None."""

@final
class DStarLite:
    """D* Lite (optimized version) with the costs convention of `astar_moves`."""

    def __new__(
        cls,
        costs: NDArray[np.float64],
        start: tuple[int, int],
        goal: tuple[int, int],
        h_scale: float,
    ) -> Self: ...
    def plan(self) -> tuple[NDArray[np.int64], float] | None:
        """Repair the plan; (path, cost) or None if unreachable."""
    def move_start(self, start: tuple[int, int]) -> None:
        """Move the start; later keys add the heuristic distance moved to km."""
    def update(self, row0: int, col0: int, block: NDArray[np.float64]) -> int:
        """Replace the costs of the (h, w, 8) window at (row0, col0); returns the number of
        moves that changed."""
    @property
    def expansions(self) -> int:
        """Cells expanded by the last `plan`."""
    @property
    def goal(self) -> tuple[int, int]: ...
    @property
    def start(self) -> tuple[int, int]: ...

@final
class CellStore:
    """Per-cell bounded samples of a crowd-flow mapper, keyed by cell (row, col).

    Each cell keeps the ``cap`` movements with the smallest keys among the non-slow ones
    it was fed (bottom-k sampling): the keys are the movements' priorities, or with
    ``float_keys`` the float keys given to `ingest`; ties go to the movement fed first,
    so the sample is the same whichever chunks the movements came in. A cell also counts
    every movement fed (slow ones too) and is dirty from its first movement, and again
    after every non-slow one or `mark_all_dirty`, until `take_dirty`.
    """

    def __new__(cls, cap: int, float_keys: bool) -> Self:
        """An empty store of at most ``cap`` (>= 1; ValueError otherwise) samples per cell,
        ordered by the u64 priorities, or with ``float_keys`` by the keys given to
        `ingest` (NaN after every number, -0.0 equal to 0.0, as numpy sorts)."""
    def __len__(self) -> int:
        """Number of cells fed so far."""
    def ingest(
        self,
        rows: NDArray[np.int64],
        cols: NDArray[np.int64],
        priority: NDArray[np.uint64],
        velocity: NDArray[np.float64],
        time: NDArray[np.float64],
        slow: NDArray[np.bool_],
        key: NDArray[np.float64] | None = None,
    ) -> None:
        """Feed N movements, in order: each one's cell (``rows``, ``cols``, (N,)), random
        ``priority`` (N,), ``velocity`` (N, 2) m/s, ``time`` (N,) s (NaN: unknown) and
        ``slow`` (N,) (counted, not sampled); ``key`` (N,) exactly when the store has
        float keys (ValueError otherwise, or on inconsistent shapes)."""
    def feed(
        self,
        observations: NDArray[np.float64],
        dt: float,
        min_speed: float,
        seed: int,
        first_index: int,
        origin: tuple[float, float],
        resolution: float,
        extent: tuple[int, int, float, float, float, float] | None = None,
        time: NDArray[np.float64] | None = None,
    ) -> tuple[int, int] | None:
        """Feed N ``observations`` [x, y, l, theta] (N, 4) as `crowdmap.CrowdMapper`'s
        ``partial_fit`` does without forgetting, in one pass: movement i (of the mapper's
        ``first_index + i``) gets priority splitmix64(index ^ splitmix64(``seed``)),
        velocity (l / ``dt``) (cos theta, sin theta), is slow below ``min_speed`` m/s
        and lands in the cell of `crowdmap.grid.cell_indices` on the grid of ``origin``
        and ``resolution``; with ``extent`` (rows, cols, x_min, y_min, x_max, y_max),
        movements off those cells or outside that rectangle are counted, not fed.
        ``time`` (N,) s, NaN if None. Only for a store without float keys (ValueError).

        Returns
        -------
        tuple of (slow, outside) counts, or None
            None, having fed nothing, if a value is not finite or an l is negative.
        """
    def mark_all_dirty(self) -> None:
        """Mark every cell dirty (with forgetting, when the newest time advanced)."""
    def take_dirty(
        self,
    ) -> tuple[
        NDArray[np.int64],
        NDArray[np.int64],
        NDArray[np.float64],
        NDArray[np.uint64],
        NDArray[np.float64],
    ]:
        """The dirty cells, in the order they were first fed, and their samples; clears
        their dirty flags.

        Returns
        -------
        cells : shape (C, 2), int64
            (row, col) of each dirty cell.
        offsets : shape (C + 1,), int64
            Cell c owns samples ``offsets[c]:offsets[c + 1]``, sorted by key (ties: fed
            first).
        velocity : shape (S, 2), m/s
        priority : shape (S,), uint64
        time : shape (S,), s
        """
    def recluster(
        self,
        angle: NDArray[np.float64],
        speed: NDArray[np.float64],
        weight: NDArray[np.float64],
        count: NDArray[np.int64],
        kappa: NDArray[np.float64],
        speed_std: NDArray[np.float64],
        row0: int,
        col0: int,
        seed: int,
        n_init: int,
        max_iter: int,
        selection: str | None,
        wss_threshold: float,
        min_wss_drop: float,
        min_observations: int,
        median: bool,
        eight: bool,
        default_speed_std: float,
        min_speed_std: float,
        default_kappa: float,
    ) -> int:
        """Re-cluster the dirty cells and write their modes into the layers, in place;
        clears their dirty flags and returns how many cells were clustered.

        The same as `take_dirty`, then `kmeans_cells` (max_k = the layers' K, each cell
        seeded from `seed` and its key as `crowdmap.mapper._cell_seeds` does) and
        `cell_modes` on the cells with at least `min_observations` samples, the von Mises
        concentrations of `crowdmap.flowmap.kappa_from_resultant` (`default_kappa` for a
        mode with fewer than two members; their powers round as libm's, not numpy's, which can move
        them by a relative 1e-13), and the
        other cells' modes removed (NaN, count 0), without handing the samples to Python.

        Parameters
        ----------
        angle, speed, weight, kappa, speed_std : shape (rows, cols, K), float64, writable
        count : shape (rows, cols, K), int64, writable
            The map's layers (`crowdmap.mapper._Layers`); layer cell (i, j) is store cell
            (row0 + i, col0 + j). ValueError if a dirty cell lies outside them (nothing
            is taken then) or on inconsistent shapes.
        """
    def take_counts(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(row, col) (C, 2) and count of movements fed (C,) of the cells whose count
        changed since the last call, in the order they were first fed."""
    @property
    def bounds(self) -> tuple[int, int, int, int] | None:
        """(row_min, col_min, row_max, col_max) of the cells fed, None if none."""
