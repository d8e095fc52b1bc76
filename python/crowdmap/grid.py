"""The regular grid every crowdmap layer lives on.

Cell (row, col) covers x in [x0 + col * res, x0 + (col + 1) * res) and y in
[y0 + row * res, y0 + (row + 1) * res), where (x0, y0) = `origin` is the world position of
the lower-left corner of cell (0, 0). Rows grow northwards (+y), columns eastwards (+x).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError

# Coordinates within this many cells below a cell boundary count as on it, so that
# indices computed from different but equal origins (x / r - c0 versus (x - c0 r) / r)
# agree despite float round-off.
_BOUNDARY_EPS = 1e-9


def cell_indices(
    xy: NDArray[np.float64], origin: tuple[float, float], resolution: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Unbounded (row, col) of world points on a grid with `origin` and `resolution`.

    Parameters
    ----------
    xy
        Points, shape (N, 2), metres.
    origin
        World (x, y) of cell (0, 0)'s lower-left corner, metres.
    resolution
        Cell side, metres.

    Returns
    -------
    rows, cols : ndarray of int64, shape (N,)
        May be negative or beyond any grid's shape.
    """
    col = np.floor((xy[:, 0] - origin[0]) / resolution + _BOUNDARY_EPS)
    row = np.floor((xy[:, 1] - origin[1]) / resolution + _BOUNDARY_EPS)
    # clipped so that a far-off position (a corrupt coordinate) casts without overflow
    return to_index(row), to_index(col)


def to_index(values: NDArray[np.float64]) -> NDArray[np.int64]:
    """Whole floats (cell indices, shape any) as int64, those beyond +-2^62 clipped there,
    so that a far-off position (a corrupt coordinate) casts without overflow."""
    return np.clip(values, -_INDEX_LIMIT, _INDEX_LIMIT).astype(np.int64)


def _whole(value: object) -> int:
    """`value` as an int if it is a whole number (2, np.int64(2), 2.0), else ValueError."""
    try:
        return operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        f = float(value)  # type: ignore[arg-type]
        if not f.is_integer():
            raise ValueError(value) from None
        return int(f)


_INDEX_LIMIT = float(2**62)


@dataclass(frozen=True)
class Grid:
    """A regular 2-D grid.

    Parameters
    ----------
    origin
        World (x, y) of the lower-left corner of cell (0, 0), metres.
    resolution
        Cell side, metres.
    shape
        (rows, cols).
    """

    origin: tuple[float, float]
    resolution: float
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        origin = as_array(self.origin, "origin")
        if origin.shape != (2,):
            raise InputError(f"origin: expected (x, y), got shape {origin.shape}")
        object.__setattr__(self, "origin", (float(origin[0]), float(origin[1])))
        object.__setattr__(self, "resolution", positive(self.resolution, "resolution"))
        try:
            rows, cols = (_whole(v) for v in self.shape)
        except (TypeError, ValueError):  # int() would take (2.7, 3.2) for (2, 3)
            raise InputError(f"shape: expected whole (rows, cols), got {self.shape!r}") from None
        if rows < 1 or cols < 1:
            raise InputError(f"shape: expected (rows, cols) >= 1, got {tuple(self.shape)}")
        object.__setattr__(self, "shape", (rows, cols))

    @classmethod
    def from_extent(cls, extent: tuple[float, float, float, float], resolution: float) -> Grid:
        """The grid of `resolution` whose cells cover `extent` = (x_min, y_min, x_max, y_max)."""
        try:
            x_min, y_min, x_max, y_max = (float(v) for v in extent)
        except (TypeError, ValueError):
            raise InputError(
                f"extent: expected four numbers (x_min, y_min, x_max, y_max), got {extent!r}"
            ) from None
        if not (x_max > x_min and y_max > y_min):
            raise InputError(
                f"extent: expected (x_min, y_min, x_max, y_max) with max > min, got {extent}"
            )
        res = positive(resolution, "resolution")
        cols = max(1, math.ceil((x_max - x_min) / res - 1e-9))
        rows = max(1, math.ceil((y_max - y_min) / res - 1e-9))
        return cls((x_min, y_min), res, (rows, cols))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) covered by the grid, metres."""
        x0, y0 = self.origin
        rows, cols = self.shape
        return (x0, y0, x0 + cols * self.resolution, y0 + rows * self.resolution)

    def cell_of(
        self, xy: ArrayLike
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        """Cells containing world points.

        Parameters
        ----------
        xy
            Points, shape (N, 2) (or (..., 2), taken in C order, or one point (2,)),
            metres. A non-finite point lies on no cell.

        Returns
        -------
        rows, cols : ndarray of int64, shape (N,)
            Cell indices (meaningful only where `inside`).
        inside : ndarray of bool, shape (N,)
            Whether the point lies on the grid.

        Raises
        ------
        InputError
            If the last axis of `xy` is not (x, y): poses (N, 3) are refused, not read
            as 3N / 2 points.
        """
        p = np.asarray(xy, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 2:
            if p.size:  # an empty array of any shape holds no point
                raise InputError(f"xy: expected points (x, y), shape (N, 2), got {p.shape}")
        p = p.reshape(-1, 2)
        finite = np.all(np.isfinite(p), axis=1)
        row, col = cell_indices(np.where(finite[:, None], p, 0.0), self.origin, self.resolution)
        inside = finite & (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        return np.where(inside, row, 0), np.where(inside, col, 0), inside

    def cell_centers(self) -> NDArray[np.float64]:
        """World (x, y) of every cell centre, shape (rows, cols, 2), metres."""
        rows, cols = self.shape
        xs = self.origin[0] + (np.arange(cols) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(rows) + 0.5) * self.resolution
        gx, gy = np.meshgrid(xs, ys)
        return np.stack((gx, gy), axis=-1)
