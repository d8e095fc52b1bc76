"""The differential-drive odometry motion model (AMCL's, Thrun et al.'s), vectorised.

A motion between two poses is decomposed into a rotation ``rot1`` towards the direction of
travel, a translation ``trans`` and a final rotation ``rot2``. Odometry noise perturbs the
three with zero-mean Gaussians whose *variances* are

    rot1:  alpha1 * r1**2 + alpha2 * t**2
    trans: alpha3 * t**2  + alpha4 * (r1**2 + r2**2)
    rot2:  alpha1 * r2**2 + alpha2 * t**2

with ``r1``, ``r2`` the rotations folded to their distance from 0 or pi (so driving
backwards is no noisier than forwards) and ``t`` the translation: nav2 AMCL's
``DifferentialMotionModel`` with its ``alpha1..alpha4``. Below `IN_PLACE_TRANSLATION` the
direction of travel is meaningless, so the noise treats the motion as a turn in place
(``r1 = 0``), as AMCL does; the noise-free motion itself stays exact.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array
from crowdmap.errors import InputError
from crowdmap.geometry import wrap_angle

#: Translations below this (m) count as turning in place for the noise.
IN_PLACE_TRANSLATION = 0.01


def decompose(
    pose_a: ArrayLike, pose_b: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The motion from `pose_a` to `pose_b` as (rot1, trans, rot2).

    Parameters
    ----------
    pose_a, pose_b
        Poses (x, y, theta), shape (3,) or (N, 3) (broadcast), one frame.

    Returns
    -------
    rot1, trans, rot2 : ndarray
        Radians in (-pi, pi] (rot1 = 0 where trans = 0), metres >= 0, radians.
    """
    a = np.asarray(pose_a, dtype=np.float64)
    b = np.asarray(pose_b, dtype=np.float64)
    d = b[..., :2] - a[..., :2]
    trans = np.hypot(d[..., 0], d[..., 1])
    rot1 = np.where(trans > 0, wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - a[..., 2]), 0.0)
    rot2 = wrap_angle(b[..., 2] - a[..., 2] - rot1)
    return rot1, trans, rot2


def compose(
    poses: ArrayLike, rot1: ArrayLike, trans: ArrayLike, rot2: ArrayLike
) -> NDArray[np.float64]:
    """Apply (rot1, trans, rot2) to `poses`, shape (3,) or (N, 3); the inverse of
    `decompose`. Returns poses of the same shape, heading wrapped to (-pi, pi]."""
    p = np.asarray(poses, dtype=np.float64)
    r1, t, r2 = (np.asarray(v, dtype=np.float64) for v in (rot1, trans, rot2))
    heading = p[..., 2] + r1
    x = p[..., 0] + t * np.cos(heading)
    y = p[..., 1] + t * np.sin(heading)
    return np.stack((x, y, wrap_angle(heading + r2)), axis=-1)


def noise_std(
    rot1: float, trans: float, rot2: float, alpha: tuple[float, float, float, float]
) -> NDArray[np.float64]:
    """Standard deviations (rot1, trans, rot2) of the odometry noise for one motion."""
    if trans < IN_PLACE_TRANSLATION:
        r1, r2 = 0.0, _fold(float(wrap_angle(rot1 + rot2)))
    else:
        r1, r2 = _fold(rot1), _fold(rot2)
    a1, a2, a3, a4 = alpha
    t2 = trans * trans
    return np.sqrt(
        [a1 * r1 * r1 + a2 * t2, a3 * t2 + a4 * (r1 * r1 + r2 * r2), a1 * r2 * r2 + a2 * t2]
    )


def sample_motion(
    poses: ArrayLike,
    odom_prev: ArrayLike,
    odom_now: ArrayLike,
    alpha: tuple[float, float, float, float],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Move each pose by the odometry increment ``odom_prev -> odom_now``, with noise.

    Parameters
    ----------
    poses
        Shape (N, 3): particles (x, y, theta), world frame.
    odom_prev, odom_now
        Shape (3,): the odometry's poses before and after, odometry frame.
    alpha
        alpha1..alpha4 (see the module docstring), >= 0.
    rng
        Generator; draws an (N, 3) standard normal array.

    Returns
    -------
    ndarray, shape (N, 3)
    """
    p = as_array(poses, "poses", ncols=3)
    if any(a < 0 for a in alpha):
        raise InputError(f"alpha: expected four values >= 0, got {alpha}")
    rot1, trans, rot2 = (float(v) for v in decompose(odom_prev, odom_now))
    e = rng.standard_normal((p.shape[0], 3)) * noise_std(rot1, trans, rot2, alpha)
    return compose(p, rot1 - e[:, 0], trans - e[:, 1], rot2 - e[:, 2])


def _fold(angle: float) -> float:
    """Distance of `angle` from 0 or pi, whichever is nearer (AMCL's angle folding)."""
    a = abs(float(wrap_angle(angle)))
    return min(a, np.pi - a)
