"""Angles and frames: world frame (x east, y north), robot frame (x forward, y left).

Angles are radians, counter-clockwise from +x, wrapped to (-pi, pi]. A pose is
(x, y, theta) in the world frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def wrap_angle(theta: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to (-pi, pi].

    Parameters
    ----------
    theta
        Angles in radians, any shape.

    Returns
    -------
    ndarray
        Same shape, in (-pi, pi]; exactly pi for inputs congruent to pi.
    """
    if isinstance(theta, float | int):
        # Scalar fast path (10x cheaper than numpy's); Python's float % and np.mod round
        # identically (both fmod, then one add of the divisor when the signs differ).
        w = math.pi - (math.pi - theta) % (2 * math.pi)
        return np.float64(w + 2 * math.pi if w <= -math.pi else w)
    wrapped = np.pi - np.mod(np.pi - np.asarray(theta, dtype=np.float64), 2 * np.pi)
    # Round-off can land exactly on -pi (e.g. for the float just above pi): fold it over.
    return np.where(wrapped <= -np.pi, wrapped + 2 * np.pi, wrapped)


def angle_difference(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Smallest unsigned angle between directions `a` and `b` (broadcast), in [0, pi]."""
    return np.abs(wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))


def world_to_robot(xy: ArrayLike, pose: ArrayLike) -> NDArray[np.float64]:
    """Express world points in the frame of a robot at `pose`.

    Parameters
    ----------
    xy
        Points, shape (N, 2), world frame, metres.
    pose
        Robot pose (x, y, theta), world frame.

    Returns
    -------
    ndarray
        Shape (N, 2): x forward, y left, metres.
    """
    px, py, th = np.asarray(pose, dtype=np.float64)
    d = np.asarray(xy, dtype=np.float64) - (px, py)
    c, s = np.cos(th), np.sin(th)
    return np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))


def robot_to_world(xy: ArrayLike, pose: ArrayLike) -> NDArray[np.float64]:
    """Inverse of `world_to_robot`: robot-frame points (N, 2) to world points (N, 2)."""
    px, py, th = np.asarray(pose, dtype=np.float64)
    p = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(th), np.sin(th)
    return np.column_stack((px + c * p[:, 0] - s * p[:, 1], py + s * p[:, 0] + c * p[:, 1]))


def interpolate_poses(table: ArrayLike, times: ArrayLike) -> NDArray[np.float64]:
    """Poses at `times`, linearly interpolated in a time series of poses.

    Parameters
    ----------
    table
        Shape (T, 4): [t s, x m, y m, theta rad], t increasing.
    times
        Shape (N,), s, within the table's span (held at its ends outside).

    Returns
    -------
    ndarray
        Shape (N, 3): (x, y, theta), theta interpolated on the unwrapped angle and wrapped.
    """
    tab = np.asarray(table, dtype=np.float64).reshape(-1, 4)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    theta = np.unwrap(tab[:, 3])
    return np.column_stack(
        (
            np.interp(t, tab[:, 0], tab[:, 1]),
            np.interp(t, tab[:, 0], tab[:, 2]),
            wrap_angle(np.interp(t, tab[:, 0], theta)),
        )
    )
