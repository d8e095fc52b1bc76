"""The robot's simulated sensors: a pedestrian tracker and noisy wheel odometry.

Both are pure numpy and know nothing of the simulation engine: they take the true state
(world frame, metres, radians) and return what the robot's sensors would report.

`PedestrianTracker`
    Detections of the people around the robot, in the robot frame (x forward, y left),
    within a 360 degree perception range, hidden by walls and by nearer people, missed
    with a fixed probability and blurred by Gaussian position noise. Ids are the true ids:
    a real tracker's id switches, false positives, track births/deaths and latency are
    out of scope.
`WheelOdometry`
    A differential-drive odometry whose increments carry the noise of nav2 AMCL's
    ``DifferentialMotionModel`` (Thrun et al., *Probabilistic Robotics*,
    ``sample_motion_model_odometry``), integrated in the odometry's own frame.

The simulator's lidar has its own noise model; no lidar noise lives here.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.geometry import world_to_robot, wrap_angle
from crowdmap.localization.motion import IN_PLACE_TRANSLATION, compose, decompose, sample_motion

__all__ = ["IN_PLACE_TRANSLATION", "PedestrianTracker", "WheelOdometry"]


# ---------------------------------------------------------------------------- helpers


def _make_rng(seed: int | None, rng: np.random.Generator | None) -> np.random.Generator:
    """The generator from `seed` or `rng` (not both); neither means seed 0."""
    if rng is not None:
        if seed is not None:
            raise InputError("seed: give either seed or rng, not both")
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        return rng
    if seed is None:
        seed = 0
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed: expected an integer >= 0, got {seed!r}")
    return np.random.default_rng(int(seed))


def _pose(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """`value` as a finite (3,) pose [x, y, theta]."""
    arr = as_array(value, name)
    if arr.shape != (3,):
        raise InputError(f"{name}: expected a pose [x, y, theta] of shape (3,), got {arr.shape}")
    return arr


def _finite(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    return v


def _non_negative(value: float, name: str) -> float:
    v = _finite(value, name)
    if v < 0:
        raise InputError(f"{name}: expected a number >= 0, got {value!r}")
    return v


# ---------------------------------------------------------------------------- tracker


class PedestrianTracker:
    """A 360 degree pedestrian tracker with range, occlusion, misses and position noise.

    Parameters
    ----------
    perception_range
        Metres. A person is a candidate when the distance from the robot to their centre is
        at most this (the paper's 5 m).
    occlude_static
        If True, a person is hidden when the segment from the robot's centre to theirs
        crosses a static segment (touching counts; a wall exactly collinear with the sight
        line, having zero thickness, does not hide).
    occlude_people
        If True, a person is hidden when the segment from the robot's centre to theirs
        passes strictly closer than ``radius[j]`` to the centre of another person ``j``
        who is strictly nearer to the robot. Everyone in range occludes, seen or not (a
        person hidden behind a wall or missed by the detector still blocks the view).
    position_noise
        Standard deviation, metres, of the zero-mean Gaussian noise added independently to
        each robot-frame coordinate of a detection (isotropic, so the frame does not
        matter). It does not grow with range. 0 gives exact positions.
    detection_probability
        Probability, per person and per scan, that a visible person is detected,
        independently of everything else.
    seed, rng
        Randomness: a seed (int >= 0) or a `numpy.random.Generator` to draw from (shared
        with the caller), not both. Neither means seed 0.

    Notes
    -----
    Only centres are tested for visibility: a person whose centre is hidden but whose
    shoulder sticks out is not seen. Per scan the tracker draws, in the input order of the
    people in range, one uniform number (detection) and two normal numbers (noise) per
    person, whether visible or not; so the same true state and seed give the same output
    bit for bit, and toggling occlusion does not change anyone else's noise.

    Ids in the output are the caller's true ids: id switches, false positives, track
    initiation and latency of a real tracker are not modelled.

    Cost: O(N) for the range filter, then O(C * S') for static occlusion and O(C^2) for
    people occlusion, with C the people in range and S' the segments within reach of them,
    all in numpy.
    """

    def __init__(
        self,
        perception_range: float = 5.0,
        occlude_static: bool = True,
        occlude_people: bool = True,
        position_noise: float = 0.05,
        detection_probability: float = 0.95,
        seed: int | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.perception_range = positive(perception_range, "perception_range")
        self.occlude_static = bool(occlude_static)
        self.occlude_people = bool(occlude_people)
        self.position_noise = _non_negative(position_noise, "position_noise")
        p = _finite(detection_probability, "detection_probability")
        if not 0.0 <= p <= 1.0:
            raise InputError(
                f"detection_probability: expected a probability in [0, 1], "
                f"got {detection_probability!r}"
            )
        self.detection_probability = p
        self._rng = _make_rng(seed, rng)

    def __repr__(self) -> str:
        return (
            f"PedestrianTracker(perception_range={self.perception_range}, "
            f"occlude_static={self.occlude_static}, occlude_people={self.occlude_people}, "
            f"position_noise={self.position_noise}, "
            f"detection_probability={self.detection_probability})"
        )

    def observe(
        self,
        robot_pose: ArrayLike,
        ids: ArrayLike,
        xy: ArrayLike,
        radius: ArrayLike | float,
        segments: ArrayLike | None = None,
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """One scan: the people the robot detects, in its own frame.

        Parameters
        ----------
        robot_pose
            Shape (3,): true robot pose [x, y, theta], world frame, metres and radians.
        ids
            Shape (N,), integers: the people's ids (unique).
        xy
            Shape (N, 2): the people's true centres, world frame, metres.
        radius
            Shape (N,) or a scalar: the people's disc radii, metres, >= 0 (used for
            occlusion by people only).
        segments
            Shape (S, 2, 2): static segments ``[[x0, y0], [x1, y1]]``, world frame, metres:
            walls, and obstacle outlines as their edges (circles as polygons). None or an
            empty array for none.

        Returns
        -------
        ids : ndarray, shape (M,), int64
            The detected people's true ids, in input order.
        xy_robot : ndarray, shape (M, 2), float64
            Their noisy centres in the robot frame (x forward, y left), metres.

        Raises
        ------
        InputError
            Naming the argument, for a wrong shape, a non-finite value, non-integer or
            duplicate ids, or a negative radius.
        """
        pose = _pose(robot_pose, "robot_pose")
        pts = as_array(xy, "xy", ncols=2)
        n = pts.shape[0]
        ids_arr = _ids(ids, n)
        rad = _radius(radius, n)
        segs = _segments(segments)

        rel = pts - pose[:2]
        dist2 = rel[:, 0] ** 2 + rel[:, 1] ** 2
        cand = np.flatnonzero(dist2 <= self.perception_range**2)
        c = cand.size
        visible = np.ones(c, dtype=bool)
        if c:
            rel_c = rel[cand]
            dist2_c = dist2[cand]
            if self.occlude_static and segs.shape[0]:
                visible &= ~_crosses_segments(rel_c, segs - pose[:2], float(dist2_c.max()))
            if self.occlude_people and c > 1:
                visible &= ~_blocked_by_people(rel_c, dist2_c, rad[cand])
        detected = self._rng.random(c) < self.detection_probability
        noise = self._rng.normal(0.0, self.position_noise, size=(c, 2))
        keep = visible & detected
        out = world_to_robot(pts[cand[keep]], pose) + noise[keep]
        return ids_arr[cand[keep]], out


def _ids(ids: ArrayLike, n: int) -> NDArray[np.int64]:
    arr = np.asarray(ids)
    if arr.size == 0 and n == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"ids: expected integers, got dtype {arr.dtype}")
    if arr.shape != (n,):
        raise InputError(f"ids: expected shape ({n},) to match xy, got {arr.shape}")
    out = arr.astype(np.int64)
    if n > 1:
        s = np.sort(out)
        dup = s[1:] == s[:-1]
        if dup.any():
            raise InputError(f"ids: expected unique ids, {s[1:][dup][0]} repeats")
    return out


def _radius(radius: ArrayLike | float, n: int) -> NDArray[np.float64]:
    arr = as_array(radius, "radius")
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise InputError(f"radius: expected a scalar or shape ({n},) to match xy, got {arr.shape}")
    if n and arr.min() < 0:
        raise InputError(f"radius: expected radii >= 0, got {arr.min()}")
    return arr


def _segments(segments: ArrayLike | None) -> NDArray[np.float64]:
    if segments is None:
        return np.zeros((0, 2, 2))
    arr = as_array(segments, "segments")
    if arr.size == 0:
        return np.zeros((0, 2, 2))
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise InputError(f"segments: expected shape (S, 2, 2), got {arr.shape}")
    return arr


def _crosses_segments(
    targets: NDArray[np.float64], segs: NDArray[np.float64], reach2: float
) -> NDArray[np.bool_]:
    """Whether the segment from the origin to each target crosses any of `segs`.

    Parameters
    ----------
    targets
        (C, 2) points relative to the robot.
    segs
        (S, 2, 2) segments relative to the robot.
    reach2
        Squared distance of the farthest target: segments farther than that from the
        origin cannot cross any sight line and are skipped.

    Returns
    -------
    ndarray
        (C,) bool.
    """
    a = segs[:, 0, :]
    s = segs[:, 1, :] - a
    # Closest point of each segment to the origin (the robot): prefilter by reach.
    ss = s[:, 0] ** 2 + s[:, 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ss > 0, -(a[:, 0] * s[:, 0] + a[:, 1] * s[:, 1]) / ss, 0.0)
    t = np.clip(t, 0.0, 1.0)
    near = (a[:, 0] + t * s[:, 0]) ** 2 + (a[:, 1] + t * s[:, 1]) ** 2 <= reach2
    if not near.any():
        return np.zeros(targets.shape[0], dtype=bool)
    a, s = a[near], s[near]
    # Sight line r (origin + t*r, t in [0, 1]) against segment a + u*s, u in [0, 1]:
    # t = (a x s) / (r x s), u = (a x r) / (r x s); cross both sides by sign(r x s).
    rx, ry = targets[:, 0:1], targets[:, 1:2]  # (C, 1)
    denom = rx * s[:, 1] - ry * s[:, 0]  # (C, S')
    t_num = a[:, 0] * s[:, 1] - a[:, 1] * s[:, 0]  # (S',)
    u_num = a[:, 0] * ry - a[:, 1] * rx  # (C, S')
    sign = np.sign(denom)
    den = np.abs(denom)
    t_num = t_num * sign
    u_num = u_num * sign
    hit = (den > 0) & (t_num >= 0) & (t_num <= den) & (u_num >= 0) & (u_num <= den)
    return hit.any(axis=1)


def _blocked_by_people(
    rel: NDArray[np.float64], dist2: NDArray[np.float64], radius: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Whether a nearer person's disc blocks the sight line to each person's centre.

    Parameters
    ----------
    rel
        (C, 2) centres relative to the robot.
    dist2
        (C,) their squared distances.
    radius
        (C,) their radii.

    Returns
    -------
    ndarray
        (C,) bool: True where some j with ``dist2[j] < dist2[i]`` has its centre strictly
        within ``radius[j]`` of the segment from the robot to centre i.
    """
    dot = rel @ rel.T  # [i, j] = c_i . c_j
    t = np.clip(dot / np.maximum(dist2, np.finfo(float).tiny)[:, None], 0.0, 1.0)
    # Squared distance from c_j to its projection t * c_i on the sight line to i.
    d2 = dist2[None, :] - 2.0 * t * dot + t * t * dist2[:, None]
    closer = dist2[None, :] < dist2[:, None]
    return (closer & (d2 < (radius * radius)[None, :])).any(axis=1)


# ---------------------------------------------------------------------------- odometry


class WheelOdometry:
    """Differential-drive wheel odometry with AMCL's odometry noise.

    Every `update` decomposes the robot's true motion between two poses into a rotation
    ``rot1`` towards the direction of travel, a straight translation ``trans`` and a
    final rotation ``rot2`` (`increment`), perturbs the three, and integrates the result
    into the odometry's own pose (`apply_increment`). The odometry frame is wherever
    `reset` put it: without noise, the pose it reports is the true pose moved rigidly so
    that the true pose at reset maps to the initial estimate.

    Parameters
    ----------
    alpha1
        Rotation noise from rotation, rad^2 / rad^2.
    alpha2
        Rotation noise from translation, rad^2 / m^2.
    alpha3
        Translation noise from translation, m^2 / m^2.
    alpha4
        Translation noise from rotation, m^2 / rad^2.
    seed, rng
        Randomness: a seed (int >= 0) or a `numpy.random.Generator` to draw from, not
        both. Neither means seed 0.

    Notes
    -----
    The alphas have nav2 AMCL's meaning for ``DifferentialMotionModel`` (its
    ``alpha1..alpha4``, whose defaults are 0.2) and ROS 1 AMCL's ``diff-corrected`` model:
    they multiply *squared* motions, and the sums are *variances*. Per increment, with
    ``r1``, ``r2`` the rotations folded to their distance from 0 or pi (whichever is
    nearer, so driving backwards is as noisy as driving forwards, as in AMCL) and ``t``
    the translation::

        rot1_hat  = rot1  - e1,  e1 ~ N(0, alpha1 * r1**2 + alpha2 * t**2)
        trans_hat = trans - e2,  e2 ~ N(0, alpha3 * t**2 + alpha4 * (r1**2 + r2**2))
        rot2_hat  = rot2  - e3,  e3 ~ N(0, alpha1 * r2**2 + alpha2 * t**2)

    where ``N(0, v)`` is a normal distribution with variance ``v`` (standard deviation
    ``sqrt(v)``). This is Probabilistic Robotics' ``sample_motion_model_odometry``, whose
    ``sample(b**2)`` draws with variance ``b**2``. So a pure 1 m translation with only
    alpha3 set has a translation error of standard deviation ``sqrt(alpha3)`` metres.
    (ROS 1's older ``diff`` model passed that variance where a standard deviation
    belonged; this class does not.)

    When the translation is below `IN_PLACE_TRANSLATION` (0.01 m), AMCL sets ``rot1 = 0``
    because the direction of travel is meaningless. Here that rule shapes only the
    noise (``r1 = 0``, ``r2`` folded from the whole heading change); the noise-free
    increment stays the exact decomposition, so that a noise-free odometry reproduces the
    true motion exactly even when the robot creeps sideways.

    The three normal numbers are drawn on every update, whatever the alphas, so the same
    seed and the same true motion give the same poses bit for bit.
    """

    def __init__(
        self,
        alpha1: float = 0.2,
        alpha2: float = 0.2,
        alpha3: float = 0.2,
        alpha4: float = 0.2,
        seed: int | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.alpha1 = _non_negative(alpha1, "alpha1")
        self.alpha2 = _non_negative(alpha2, "alpha2")
        self.alpha3 = _non_negative(alpha3, "alpha3")
        self.alpha4 = _non_negative(alpha4, "alpha4")
        self._rng = _make_rng(seed, rng)
        self._pose = np.zeros(3)

    def __repr__(self) -> str:
        return (
            f"WheelOdometry(alpha1={self.alpha1}, alpha2={self.alpha2}, "
            f"alpha3={self.alpha3}, alpha4={self.alpha4})"
        )

    @property
    def pose(self) -> NDArray[np.float64]:
        """Shape (3,): the integrated pose [x, y, theta], odometry frame (a copy)."""
        return self._pose.copy()

    def reset(self, pose: ArrayLike | None = None, seed: int | None = None) -> NDArray[np.float64]:
        """Restart integration from `pose`.

        Parameters
        ----------
        pose
            Shape (3,): initial estimate [x, y, theta], odometry frame; default zeros.
        seed
            If given, re-seed the generator (int >= 0) with it.

        Returns
        -------
        ndarray
            Shape (3,): the new pose (theta wrapped to (-pi, pi]).
        """
        if seed is not None:
            self._rng = _make_rng(seed, None)
        if pose is None:
            self._pose = np.zeros(3)
        else:
            p = _pose(pose, "pose").copy()
            p[2] = wrap_angle(p[2])
            self._pose = p
        return self.pose

    def update(self, true_pose_prev: ArrayLike, true_pose: ArrayLike) -> NDArray[np.float64]:
        """Integrate one noisy increment of the true motion ``true_pose_prev -> true_pose``.

        Parameters
        ----------
        true_pose_prev, true_pose
            Shape (3,) each: the true poses [x, y, theta] before and after the step, in any
            one frame (world, usually): only the relative motion is used.

        Returns
        -------
        ndarray
            Shape (3,): the odometry's pose after the step, odometry frame.
        """
        alpha = (self.alpha1, self.alpha2, self.alpha3, self.alpha4)
        prev, now = _pose(true_pose_prev, "true_pose_prev"), _pose(true_pose, "true_pose")
        self._pose = sample_motion(self._pose[None, :], prev, now, alpha, self._rng)[0]
        return self.pose

    @staticmethod
    def increment(pose_a: ArrayLike, pose_b: ArrayLike) -> tuple[float, float, float]:
        """Decompose the motion from `pose_a` to `pose_b` as rotate, translate, rotate.

        Parameters
        ----------
        pose_a, pose_b
            Shape (3,) each: [x, y, theta], one frame, metres and radians.

        Returns
        -------
        rot1 : float
            Radians in (-pi, pi]: turn from heading ``theta_a`` to the direction of travel
            (0 when ``trans == 0``).
        trans : float
            Metres, >= 0: straight-line distance between the positions.
        rot2 : float
            Radians in (-pi, pi]: turn from the direction of travel to ``theta_b``.
        """
        rot1, trans, rot2 = decompose(_pose(pose_a, "pose_a"), _pose(pose_b, "pose_b"))
        return float(rot1), float(trans), float(rot2)

    @staticmethod
    def apply_increment(
        pose: ArrayLike, rot1: float, trans: float, rot2: float
    ) -> NDArray[np.float64]:
        """Inverse of `increment`: the pose reached from `pose` by rot1, trans, rot2.

        Parameters
        ----------
        pose
            Shape (3,): start [x, y, theta], metres and radians.
        rot1, trans, rot2
            Radians, metres (any sign: negative drives backwards), radians.

        Returns
        -------
        ndarray
            Shape (3,): ``[x + trans cos(theta + rot1), y + trans sin(theta + rot1),
            theta + rot1 + rot2]``, theta wrapped to (-pi, pi].
        """
        p = _pose(pose, "pose")
        r1, t, r2 = _finite(rot1, "rot1"), _finite(trans, "trans"), _finite(rot2, "rot2")
        return compose(p, r1, t, r2)
