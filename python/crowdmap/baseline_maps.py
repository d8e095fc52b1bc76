"""Simple reference maps that a learned flow map has to beat.

- `uninformed_map`: all eight compass directions in every cell that has modes, the map of
  someone who knows where people walk but not which way.
- `histogram_map`: in every such cell, only the most frequent of the eight compass
  directions of the observations that started there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from crowdmap._validation import as_array
from crowdmap.flowmap import FlowMap
from crowdmap.geometry import wrap_angle

_EIGHT = wrap_angle(np.arange(8) * (np.pi / 4))


def uninformed_map(like: FlowMap) -> FlowMap:
    """Eight equal-weight directions (multiples of pi/4) in each cell of `like` with modes."""
    rows, cols = like.grid.shape
    has = like.n_modes > 0
    angle = np.full((rows, cols, 8), np.nan)
    angle[has] = _EIGHT
    weight = np.where(has[..., None], np.full((rows, cols, 8), 1 / 8), np.nan)
    count = np.zeros((rows, cols, 8), dtype=np.int64)
    meta = {"baseline": "uninformed", "like": like.meta}
    return FlowMap(
        like.grid, angle, np.full_like(angle, np.nan), weight, count, like.cell_count, meta
    )


def histogram_map(observations: ArrayLike, like: FlowMap) -> FlowMap:
    """The most frequent compass direction (of eight) per cell of `like` with modes.

    Parameters
    ----------
    observations
        Shape (N, 4), [x, y, l, theta]: the observations `like` was built from.
    like
        The map whose grid and set of cells with modes are reused.

    Returns
    -------
    FlowMap
        One mode per cell (ties go to the smaller sector index, counter-clockwise from +x).
    """
    obs = as_array(observations, "observations", ncols=4)
    rows, cols, inside = like.grid.cell_of(obs[:, :2])
    sector = np.mod(np.round(obs[:, 3] / (np.pi / 4)).astype(np.int64), 8)
    r, c, s = rows[inside], cols[inside], sector[inside]
    hist = np.zeros((*like.grid.shape, 8), dtype=np.int64)
    np.add.at(hist, (r, c, s), 1)
    has = (like.n_modes > 0) & (hist.sum(axis=2) > 0)
    best = np.argmax(hist, axis=2)
    angle = np.where(has, _EIGHT[best], np.nan)[..., None]
    weight = np.where(has, 1.0, np.nan)[..., None]
    count = np.where(has, hist.max(axis=2), 0)[..., None]
    meta = {"baseline": "histogram", "like": like.meta}
    return FlowMap(
        like.grid, angle, np.full_like(angle, np.nan), weight, count, like.cell_count, meta
    )
