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
    A differential-drive odometry simulated at wheel level: each wheel's measured travel
    carries a per-episode scale error and a random error whose variance grows with the
    distance the wheel rolled (`OdometryNoise`), so the drift does not depend on the step
    rate. It has its own code path, independent of the particle filter's motion model.

The simulator's lidar has its own noise model; no lidar noise lives here.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from crowdmap._config import NonNegative, settings
from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.geometry import world_to_robot

__all__ = ["OdometryNoise", "PedestrianTracker", "WheelOdometry"]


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
    return np.any(hit, axis=1)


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
    return np.any(closer & (d2 < (radius * radius)[None, :]), axis=1)


# ---------------------------------------------------------------------------- odometry


#: A relative standard deviation in [0, 0.1] (systematic errors of a few per cent at most;
#: the cap also keeps the drawn scale factors far from zero).
StdFraction = Annotated[NonNegative, Field(le=0.1)]


@settings
class OdometryNoise:
    """Error magnitudes of `WheelOdometry` (finite floats >= 0, JSON-serialisable).

    Attributes
    ----------
    scale_std
        Dimensionless. Standard deviation of the relative error of the odometry's nominal
        wheel radius, common to both wheels (a scaling error), drawn once per episode: it
        scales every measured distance, not the heading.
    diameter_ratio_std
        Dimensionless. Standard deviation of ``e_d``, the difference between the right and
        the left wheel's relative scale errors, drawn once per episode: the effect of
        unequal wheel diameters (Borenstein & Feng's ratio ``E_d``; to first order
        ``|e_d| = |E_d - 1|``). The odometry then believes in a curvature the robot does
        not drive: a heading error of ``e_d * D / b`` radians after ``D`` metres straight
        ahead, the dominant systematic error of a differential drive.
    wheel_base_std
        Dimensionless. Standard deviation of ``e_b``, the relative error of the nominal
        wheel base, drawn once per episode: the odometry assumes ``b (1 + e_b)``, so
        measured rotations are divided by ``1 + e_b`` (Borenstein & Feng's
        ``E_b = 1 / (1 + e_b)``).
    k_left, k_right
        Metres (m² of variance per metre rolled). The random error of each wheel's
        measured travel over a step is zero-mean Gaussian with variance ``k * |d|``, ``d``
        the distance that wheel rolled (Chong & Kleeman 1997). A wheel's random error
        after rolling ``D`` metres therefore has standard deviation ``sqrt(k * D)``,
        however finely the motion is sampled.

    Notes
    -----
    The defaults are those of a calibrated indoor robot on a hard floor; their derivation
    (literature, and the one calibration against the paper's odometry row, reproducible
    with ``benchmarks/odometry_calibration.py``) is documented in the README. See
    `WheelOdometry` for the references.
    """

    scale_std: StdFraction = 0.005
    diameter_ratio_std: StdFraction = 0.0002
    wheel_base_std: StdFraction = 0.005
    k_left: NonNegative = 1.5e-6
    k_right: NonNegative = 1.5e-6

    def scaled(self, factor: float) -> OdometryNoise:
        """Every error standard deviation times `factor` (the random variances ``k``
        times ``factor**2``): ``OdometryNoise().scaled(10)`` is an uncalibrated robot."""
        f = _non_negative(factor, "factor")
        return OdometryNoise(
            scale_std=self.scale_std * f,
            diameter_ratio_std=self.diameter_ratio_std * f,
            wheel_base_std=self.wheel_base_std * f,
            k_left=self.k_left * f * f,
            k_right=self.k_right * f * f,
        )

    @classmethod
    def none(cls) -> OdometryNoise:
        """Perfect odometry: every error zero."""
        return cls(
            scale_std=0.0, diameter_ratio_std=0.0, wheel_base_std=0.0, k_left=0.0, k_right=0.0
        )


def _wrap(angle: float) -> float:
    """`angle` wrapped to (-pi, pi] (scalar)."""
    a = math.remainder(angle, math.tau)
    return math.pi if a == -math.pi else a


def _sinc(x: float) -> float:
    """sin(x) / x, 1 at 0."""
    return math.sin(x) / x if abs(x) > 1e-9 else 1.0


class WheelOdometry:
    """Differential-drive wheel odometry with systematic and distance-driven random errors.

    Every `update` turns the robot's true motion over one step into the travel of its two
    wheels, corrupts each wheel's travel as a real encoder-based odometry would, and
    integrates the measured motion into the odometry's own pose. The odometry frame is
    wherever `reset` put it: without noise, the pose it reports is the true pose moved
    rigidly so that the true pose at reset maps to the initial estimate.

    Parameters
    ----------
    noise
        The error magnitudes (`OdometryNoise`); default ``OdometryNoise()``.
    wheel_base
        Metres, > 0: distance between the two drive wheels. `CrowdEpisode` passes the
        simulated robot's ``EngineConfig.wheel_axis`` (0.23 m, a small indoor robot) so
        that the odometry measures the wheels of the robot that is simulated; the default
        is the same value.
    seed, rng
        Randomness: a seed (int >= 0) or a `numpy.random.Generator` to draw from, not
        both. Neither means seed 0.

    Notes
    -----
    Per step, the true relative motion ``(dx, dy, dtheta)`` (in the frame of the pose
    before the step) is read as a circular arc of length ``s`` turning by ``dtheta`` (a
    differential drive's motion at constant wheel speeds); a component across the arc's
    chord, which a differential drive cannot make and which appears only through the
    simulator's discretisation, is passed through unchanged. The wheels roll
    ``d_L = s - b dtheta / 2`` and ``d_R = s + b dtheta / 2`` (``b`` the wheel base) and
    are measured as::

        d_L' = d_L + e_L d_L + sqrt(k_left  |d_L|) n_L
        d_R' = d_R + e_R d_R + sqrt(k_right |d_R|) n_R
        s'      = (d_L' + d_R') / 2
        dtheta' = (d_R' - d_L') / (b (1 + e_b))

    with ``n_L``, ``n_R`` standard normal numbers drawn at every step, and the systematic
    errors ``e_L = e_s - e_d / 2``, ``e_R = e_s + e_d / 2`` and ``e_b`` drawn at
    construction and at every `reset`, then held for the episode: ``e_s`` (common
    scale) ``~ N(0, scale_std**2)``, ``e_d`` (diameter ratio)
    ``~ N(0, diameter_ratio_std**2)``, ``e_b`` (wheel base) ``~ N(0, wheel_base_std**2)``.

    * Systematic errors: unequal wheel diameters and an uncertain effective wheel base are
      the dominant systematic odometry errors of a differential drive (J. Borenstein and
      L. Feng, "Measurement and correction of systematic odometry errors in mobile
      robots", IEEE Trans. Robotics and Automation 12(6), 1996, the UMBmark test); a
      wrong average wheel diameter adds a scaling error. They are fixed for a robot, so
      they are drawn once per episode.
    * Random errors: wheel slip, floor roughness and encoder quantisation, modelled as
      independent per wheel with variance proportional to the distance rolled
      (K. S. Chong and L. Kleeman, "Accurate odometry and error modelling for a mobile
      robot", Proc. IEEE ICRA 1997, pp. 2783-2788; the same model is the textbook one in
      R. Siegwart and I. Nourbakhsh, *Introduction to Autonomous Mobile Robots*, MIT
      Press 2004, section 5.2.4). Summed over steps, the variance depends only on the
      distance rolled, not on how many steps it was cut into, so the odometry's drift is
      independent of the simulator's step rate (to first order, the pose composition
      being nonlinear, and as long as no wheel reverses within one step, since a step
      sees only its net motion).

    This model is deliberately separate from `crowdmap.localization.motion`, the
    particle filter's motion model: a filter is not handed its own noise model.

    Per update two normal numbers are drawn, and per reset three, whatever the noise
    magnitudes: the same seed and the same true motion give the same poses bit for bit.
    """

    def __init__(
        self,
        noise: OdometryNoise | None = None,
        wheel_base: float = 0.23,
        seed: int | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        if noise is None:
            noise = OdometryNoise()
        elif not isinstance(noise, OdometryNoise):
            raise InputError(f"noise: expected an OdometryNoise, got {type(noise).__name__}")
        self.noise = noise
        self.wheel_base = _finite(wheel_base, "wheel_base")
        if self.wheel_base <= 0:
            raise InputError(
                f"wheel_base: expected a positive number of metres, got {wheel_base!r}"
            )
        self._rng = _make_rng(seed, rng)
        self._pose = np.zeros(3)
        self._draw_systematic()

    def __repr__(self) -> str:
        return f"WheelOdometry(noise={self.noise!r}, wheel_base={self.wheel_base})"

    @property
    def pose(self) -> NDArray[np.float64]:
        """Shape (3,): the integrated pose [x, y, theta], odometry frame (a copy)."""
        return self._pose.copy()

    @property
    def systematic(self) -> dict[str, float]:
        """This episode's systematic errors (dimensionless): ``scale_left``,
        ``scale_right`` (each wheel's relative scale error, ``e_L`` and ``e_R``) and
        ``wheel_base`` (``e_b``)."""
        return {"scale_left": self._e_left, "scale_right": self._e_right, "wheel_base": self._e_b}

    def _draw_systematic(self) -> None:
        z = self._rng.standard_normal(3)
        common = float(self.noise.scale_std * z[0])
        ratio = float(self.noise.diameter_ratio_std * z[1])
        self._e_left, self._e_right = common - 0.5 * ratio, common + 0.5 * ratio
        self._e_b = float(self.noise.wheel_base_std * z[2])

    def reset(self, pose: ArrayLike | None = None, seed: int | None = None) -> NDArray[np.float64]:
        """Start a new episode from `pose`, with newly drawn systematic errors.

        Parameters
        ----------
        pose
            Shape (3,): initial estimate [x, y, theta], odometry frame; default zeros.
        seed
            If given, re-seed the generator (int >= 0) with it first.

        Returns
        -------
        ndarray
            Shape (3,): the new pose (theta wrapped to (-pi, pi]).
        """
        if pose is None:
            p = np.zeros(3)
        else:
            p = _pose(pose, "pose").copy()
            p[2] = _wrap(float(p[2]))
        if seed is not None:
            self._rng = _make_rng(seed, None)
        self._pose = p
        self._draw_systematic()
        return self.pose

    def update(self, true_pose_prev: ArrayLike, true_pose: ArrayLike) -> NDArray[np.float64]:
        """Integrate the measured motion of one step ``true_pose_prev -> true_pose``.

        Parameters
        ----------
        true_pose_prev, true_pose
            Shape (3,) each: the true poses [x, y, theta] before and after the step, in any
            one frame (world, usually), metres and radians: only the relative motion is
            used.

        Returns
        -------
        ndarray
            Shape (3,): the odometry's pose after the step, odometry frame.
        """
        px, py, pth = _pose(true_pose_prev, "true_pose_prev")
        qx, qy, qth = _pose(true_pose, "true_pose")
        n_left, n_right = self._rng.standard_normal(2)
        # True motion in the frame of the pose before the step.
        c, s = math.cos(pth), math.sin(pth)
        wx, wy = qx - px, qy - py
        dx, dy = c * wx + s * wy, -s * wx + c * wy
        dth = _wrap(qth - pth)
        # As an arc: its chord points at dth / 2 and is s * sinc(dth / 2) long.
        half = 0.5 * dth
        ch, sh = math.cos(half), math.sin(half)
        along, side = dx * ch + dy * sh, -dx * sh + dy * ch
        arc = along / _sinc(half)
        b = self.wheel_base
        d_left, d_right = arc - 0.5 * b * dth, arc + 0.5 * b * dth
        nz = self.noise
        err_left = self._e_left * d_left + math.sqrt(nz.k_left * abs(d_left)) * n_left
        err_right = self._e_right * d_right + math.sqrt(nz.k_right * abs(d_right)) * n_right
        # Measured arc, from the measured wheel travels (as corrections, so that zero
        # noise gives back the true arc exactly).
        arc_m = arc + 0.5 * (err_left + err_right)
        dth_m = (dth + (err_right - err_left) / b) / (1.0 + self._e_b)
        half_m = 0.5 * dth_m
        along_m = arc_m * _sinc(half_m)
        cm, sm = math.cos(half_m), math.sin(half_m)
        mx, my = along_m * cm - side * sm, along_m * sm + side * cm
        ox, oy, oth = self._pose
        co, so = math.cos(oth), math.sin(oth)
        self._pose = np.array([ox + co * mx - so * my, oy + so * mx + co * my, _wrap(oth + dth_m)])
        return self.pose
