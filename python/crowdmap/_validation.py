"""Argument checks shared by the public functions (internal)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap.errors import InputError


def as_array(value: ArrayLike, name: str, ncols: int | None = None) -> NDArray[np.float64]:
    """Return `value` as a finite float64 array; with `ncols`, of shape (N, ncols).

    Raises
    ------
    InputError
        Naming `name`, if the shape is wrong or a value is NaN or infinite.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected an array of numbers ({exc})") from None
    if ncols is not None:
        if arr.ndim == 1 and arr.size == 0:
            arr = arr.reshape(0, ncols)
        if arr.ndim != 2 or arr.shape[1] != ncols:
            raise InputError(f"{name}: expected shape (N, {ncols}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(
            f"{name}: expected finite values, found {arr[tuple(bad)]} at {bad.tolist()}"
        )
    return arr


def number(value: float, name: str) -> float:
    """Return `value` as a float (NaN and infinities included), else raise `InputError`."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None


def positive(value: float, name: str) -> float:
    """Return `value` as a float if it is finite and > 0, else raise `InputError`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    return v
