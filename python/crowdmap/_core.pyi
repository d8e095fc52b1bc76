"""Typed stub of the compiled module `crowdmap._core` (Rust, see src/)."""

import numpy as np
from numpy.typing import NDArray

__version__: str

def kmeans_cells(
    points: NDArray[np.float64],
    offsets: NDArray[np.int64],
    seeds: NDArray[np.uint64],
    max_k: int,
    n_init: int = 3,
    max_iter: int = 100,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Cluster many cells' 2-D points with K-means for every K in 1..max_k, in parallel.

    Cell ``c`` owns ``points[offsets[c]:offsets[c + 1]]``. For K >= 2, each of ``n_init``
    restarts seeds with k-means++ and runs at most ``max_iter`` Lloyd iterations; the
    restart with the lowest within-cluster sum of squares is kept. Each cell draws from its
    own generator seeded with ``seeds[c]``, so a cell's result does not depend on the other
    cells in the batch or on thread scheduling.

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

    Returns
    -------
    wss : shape (C, max_k)
        Within-cluster sum of squares for K = 1..max_k (index K - 1); NaN where K exceeds
        the cell's number of points.
    centers : shape (C, max_k, max_k, 2)
        ``centers[c, K - 1, j]`` is cluster j's centre for K clusters; NaN for j >= K.
    counts : shape (C, max_k, max_k), int64
        Points per cluster, likewise; clusters are ordered by decreasing count.
    mean_norm : shape (C, max_k, max_k)
        Mean Euclidean norm of each cluster's points (for velocity vectors: mean speed).

    Raises
    ------
    ValueError
        If shapes or offsets are inconsistent or a count parameter is 0.
    """
