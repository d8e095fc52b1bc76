"""Pedestrian tracks: who was where, when.

A `Tracks` holds every sample of every pedestrian as flat arrays sorted by (id, t), the
form the dataset readers return and the observation builder consumes.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array
from crowdmap.errors import InputError


@dataclass(frozen=True)
class Tracks:
    """Pedestrian positions over time, sorted by (id, t).

    Parameters
    ----------
    id
        Pedestrian id per sample, shape (N,), int64.
    t
        Time per sample, shape (N,), seconds; strictly increasing within each id.
    xy
        World position per sample, shape (N, 2), metres.
    source
        Where the tracks came from (a file path or a description), for error messages and
        map metadata.
    clock
        The absolute time of ``t = 0``, s, for a recording that states it (ATC files: Unix
        time; ROS bags: the bag's clock, Unix time when recorded live); None for one timed
        from its own first frame (ETH/UCY, THÖR).
        With it, several recordings share one time line (``clock + t``), as forgetting
        across them needs.

    Raises
    ------
    InputError
        If shapes disagree, a value is not finite, or the samples are not sorted by (id, t)
        with strictly increasing time per id. Use `Tracks.from_unsorted` for unsorted data.
    """

    id: NDArray[np.int64]
    t: NDArray[np.float64]
    xy: NDArray[np.float64]
    source: str = ""
    clock: float | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.id)
        if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
            raise InputError(f"id: expected a 1-D integer array, got {ids.dtype} {ids.shape}")
        t = as_array(self.t, "t")
        xy = as_array(self.xy, "xy", ncols=2)
        if t.shape != ids.shape or xy.shape[0] != ids.shape[0]:
            raise InputError(
                "id, t, xy: expected equal lengths, "
                f"got {ids.shape[0]}, {t.shape[0]}, {xy.shape[0]}"
            )
        ids = ids.astype(np.int64)
        same = ids[1:] == ids[:-1]
        if np.any(ids[1:] < ids[:-1]) or np.any(same & (t[1:] <= t[:-1])):
            raise InputError("tracks: expected samples sorted by id, then strictly increasing t")
        if self.clock is not None and not np.isfinite(self.clock):
            raise InputError(f"clock: expected a finite time in s or None, got {self.clock!r}")
        object.__setattr__(self, "id", ids)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "xy", xy)
        if self.clock is not None:
            object.__setattr__(self, "clock", float(self.clock))

    @classmethod
    def from_unsorted(
        cls,
        id: ArrayLike,
        t: ArrayLike,
        xy: ArrayLike,
        source: str = "",
        clock: float | None = None,
    ) -> Tracks:
        """Sort samples by (id, t) and build `Tracks` (same parameters as the class)."""
        ids = np.asarray(id)
        tt = as_array(t, "t")
        order = np.lexsort((tt, ids))
        return cls(ids[order], tt[order], np.asarray(xy, dtype=np.float64)[order], source, clock)

    def __len__(self) -> int:
        return int(self.id.shape[0])

    @property
    def n_pedestrians(self) -> int:
        """Number of distinct pedestrian ids."""
        return int(np.unique(self.id).size)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, seconds (0 when empty)."""
        return float(self.t.max() - self.t.min()) if len(self) else 0.0

    def split(self) -> Iterator[tuple[int, NDArray[np.float64], NDArray[np.float64]]]:
        """Yield (id, t (M,), xy (M, 2)) for each pedestrian, in id order."""
        if not len(self):
            return
        starts = np.flatnonzero(np.r_[True, self.id[1:] != self.id[:-1]])
        ends = np.r_[starts[1:], len(self)]
        for s, e in zip(starts, ends, strict=True):
            yield int(self.id[s]), self.t[s:e], self.xy[s:e]
