"""From tracks to the paper's observations, and what a robot would see of them.

An observation is one pedestrian's movement over a window of `dt` seconds,
m = [x, y, l, theta]: start position (metres, world frame), distance walked (metres) and
direction of the displacement (radians, (-pi, pi]). Arrays of observations have shape
(N, 4) with these columns.
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.geometry import robot_to_world, world_to_robot, wrap_angle
from crowdmap.tracks import Tracks

#: Column order of an observation array.
COLUMNS = ("x", "y", "l", "theta")

# Window ends may fall this close past a track's last sample (float round-off in times).
_TIME_EPS = 1e-9


@overload
def observations_from_tracks(
    tracks: Tracks,
    dt: float = ...,
    stride: float | None = ...,
    start: float | None = ...,
    until: float | None = ...,
    return_time: Literal[False] = ...,
) -> NDArray[np.float64]: ...


@overload
def observations_from_tracks(
    tracks: Tracks,
    dt: float = ...,
    stride: float | None = ...,
    start: float | None = ...,
    until: float | None = ...,
    *,
    return_time: Literal[True],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...


def observations_from_tracks(
    tracks: Tracks,
    dt: float = 1.0,
    stride: float | None = None,
    start: float | None = None,
    until: float | None = None,
    return_time: bool = False,
) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Build observations [x, y, l, theta] from tracks by linear interpolation.

    Windows start at each track's first sample and every `stride` seconds after it; a window
    is used only if the track covers it entirely (no extrapolation). Positions at window
    start and end are linearly interpolated between samples, so 0.4 s annotations give
    exact 1 s windows rather than 1.2 s ones.

    Parameters
    ----------
    tracks
        Pedestrian tracks (the readers in `crowdmap.datasets` return them).
    dt
        Window length Δt, seconds (the paper's 1 s).
    stride
        Time between window starts on one track, seconds; default `dt` (windows touch
        but do not overlap). A smaller stride gives overlapping windows.
    start, until
        Keep only windows starting at t >= `start` and t < `until`, seconds (the times of
        `tracks`); None means unbounded.

    return_time
        Also return each window's start time.

    Returns
    -------
    ndarray, shape (N, 4)
        Columns x, y (metres, window start), l (metres walked in `dt`), theta (rad).
        Ordered by track id, then start time. A window with l = 0 has theta = 0.
    ndarray, shape (N,)
        With `return_time`: each window's start, s (the times of `tracks`).
    """
    if not isinstance(tracks, Tracks):
        raise InputError(
            f"tracks: expected Tracks (crowdmap.datasets.read_tracks gives them), got "
            f"{type(tracks).__name__}"
        )
    dt = positive(dt, "dt")
    stride = dt if stride is None else positive(stride, "stride")
    lo = -np.inf if start is None else float(start)
    hi = np.inf if until is None else float(until)
    for name, value in (("start", lo), ("until", hi)):
        if np.isnan(value):
            raise InputError(f"{name}: expected a time in seconds, got NaN")
    out, starts = [], []
    for _, t, xy in tracks.split():
        if t[-1] - t[0] < dt - _TIME_EPS:
            continue
        n = int(np.floor((t[-1] - t[0] - dt + _TIME_EPS) / stride)) + 1
        t0 = t[0] + stride * np.arange(n)
        t0 = t0[(t0 >= lo) & (t0 < hi)]
        if t0.size == 0:
            continue
        t1 = np.minimum(t0 + dt, t[-1])
        p0 = np.column_stack((np.interp(t0, t, xy[:, 0]), np.interp(t0, t, xy[:, 1])))
        p1 = np.column_stack((np.interp(t1, t, xy[:, 0]), np.interp(t1, t, xy[:, 1])))
        d = p1 - p0
        out.append(np.column_stack((p0, np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]))))
        starts.append(t0)
    if not out:
        return (np.empty((0, 4)), np.empty(0)) if return_time else np.empty((0, 4))
    obs = np.concatenate(out)
    obs[:, 3] = wrap_angle(obs[:, 3])
    return (obs, np.concatenate(starts)) if return_time else obs


def local_view(
    observations: ArrayLike,
    pose: ArrayLike,
    perception_range: float = 5.0,
    frame: str = "robot",
) -> NDArray[np.float64]:
    """The observations a robot at `pose` would see.

    An observation is seen when both its start and its end lie within `perception_range`
    of the robot (the robot watched the whole movement); occlusion is not modelled here.

    Parameters
    ----------
    observations
        Shape (N, 4), [x, y, l, theta] in the world frame.
    pose
        Robot pose (x, y, theta), world frame (metres, radians).
    perception_range
        Sensing radius, metres (the paper's 5 m).
    frame
        ``"robot"`` to return positions and directions in the robot frame (x forward,
        y left), ``"world"`` to return them unchanged.

    Returns
    -------
    ndarray, shape (M, 4)
        The seen observations, in input order; l is unchanged by the frame.
    """
    obs = as_array(observations, "observations", ncols=4)
    p = as_array(pose, "pose")
    if p.shape != (3,):
        raise InputError(f"pose: expected (x, y, theta), got shape {p.shape}")
    r = positive(perception_range, "perception_range")
    if frame not in ("robot", "world"):
        raise InputError(f"frame: expected 'robot' or 'world', got {frame!r}")
    end = obs[:, :2] + obs[:, 2:3] * np.column_stack((np.cos(obs[:, 3]), np.sin(obs[:, 3])))
    seen = (np.hypot(*(obs[:, :2] - p[:2]).T) <= r) & (np.hypot(*(end - p[:2]).T) <= r)
    out = obs[seen].copy()
    if frame == "robot":
        out[:, :2] = world_to_robot(out[:, :2], p)
        out[:, 3] = wrap_angle(out[:, 3] - p[2])
    seen_obs: NDArray[np.float64] = out
    return seen_obs


def robot_to_world_observations(observations: ArrayLike, poses: ArrayLike) -> NDArray[np.float64]:
    """Place robot-frame observations in the world, each with its own robot pose.

    Parameters
    ----------
    observations
        Shape (N, 4), [x, y, l, theta] in the robot frame of each row's pose.
    poses
        Shape (N, 3) (one pose per observation) or (3,) (one for all): robot poses
        (x, y, theta), world frame.

    Returns
    -------
    ndarray, shape (N, 4)
        [x, y, l, theta] in the world frame (l unchanged).
    """
    obs = as_array(observations, "observations", ncols=4)
    p = as_array(poses, "poses")
    p = np.broadcast_to(p, (obs.shape[0], 3)) if p.shape == (3,) else p
    if p.shape != (obs.shape[0], 3):
        raise InputError(f"poses: expected shape (3,) or ({obs.shape[0]}, 3), got {p.shape}")
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    x, y = obs[:, 0], obs[:, 1]
    return np.column_stack(
        (
            p[:, 0] + c * x - s * y,
            p[:, 1] + s * x + c * y,
            obs[:, 2],
            wrap_angle(obs[:, 3] + p[:, 2]),
        )
    )


def world_to_robot_observations(observations: ArrayLike, pose: ArrayLike) -> NDArray[np.float64]:
    """Express world-frame observations in the frame of a robot at `pose`.

    The inverse of `robot_to_world_observations` for one pose. Together they move
    observations between robot frames: made at poses ``then`` (N, 3), seen from ``now``,
    ``world_to_robot_observations(robot_to_world_observations(obs, then), now)`` (with
    odometry poses, which share one frame, the world never enters).

    Parameters
    ----------
    observations
        Shape (N, 4), [x, y, l, theta], world frame.
    pose
        Shape (3,), (x, y, theta).

    Returns
    -------
    ndarray, shape (N, 4)
    """
    obs = as_array(observations, "observations", ncols=4)
    p = as_array(pose, "pose")
    if p.shape != (3,):
        raise InputError(f"pose: expected (x, y, theta), got shape {p.shape}")
    xy = world_to_robot(obs[:, :2], p)
    return np.column_stack((xy, obs[:, 2], wrap_angle(obs[:, 3] - p[2])))


class LocalObservations:
    """Turn a robot's pedestrian tracks into observations in its own frame, online.

    A robot sees pedestrians in its body frame while it moves, so the two ends of one
    pedestrian's one-second movement are measured from two different robot poses. Each
    detection is placed in the odometry frame with the odometry pose of its scan, the end of
    each window is interpolated to exactly `dt` after its start, and the displacement is
    expressed in the robot frame at the window's start. What remains is the odometry's
    error over one window; the observation does not depend on the robot's global pose,
    which is unknown here. Measured against the simulator's bird's-eye truth on a
    2-minute fountain patrol at 0.6 m/s (about 1,070 observations, people moving at least
    0.2 m): with perfect sensors the error is zero (float32 round-off: l within 1 mm);
    with odometry noise alone (AMCL-style alpha1..4 = 0.01, the simulator's former
    per-step odometry model) l is off by 0.06 m (std) and theta by 1.4 degrees (median;
    6.3 at the 90th percentile); adding the tracker's default 0.05 m position noise gives
    0.09 m and 3.8 (11.9) degrees.

    Parameters
    ----------
    dt
        Window length, s (the paper's 1 s).
    max_gap
        Longest gap between two detections of one person that is interpolated over, s;
        a longer gap starts that person's next window afresh.
    """

    def __init__(self, dt: float = 1.0, max_gap: float = 0.5) -> None:
        self.dt = positive(dt, "dt")
        self.max_gap = positive(max_gap, "max_gap")
        self.reset()

    def reset(self) -> None:
        """Forget every open window (for a new episode or recording)."""
        # id -> (window start time, start xy robot frame, start odom pose, last t, last xy odom)
        self._open: dict[
            int,
            tuple[float, NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float64]],
        ] = {}
        self._time = -np.inf

    def add(
        self, time: float, ids: ArrayLike, xy_robot: ArrayLike, odometry: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Add one scan and return the windows it completes.

        Parameters
        ----------
        time
            Scan time, s (non-decreasing across calls until `reset`).
        ids
            Track ids, shape (M,).
        xy_robot
            Detections in the robot frame, shape (M, 2), m.
        odometry
            The odometry pose (x, y, theta) at this scan.

        Returns
        -------
        start_time : ndarray, shape (K,)
            Start of each completed window, s.
        observations : ndarray, shape (K, 4)
            [x, y, l, theta] in the robot frame at the window's start.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        xy = as_array(xy_robot, "xy_robot", ncols=2)
        if xy.shape[0] != ids.size:
            raise InputError(f"ids, xy_robot: expected equal lengths, got {ids.size}, {len(xy)}")
        pose = as_array(odometry, "odometry")
        if pose.shape != (3,):
            raise InputError(f"odometry: expected (x, y, theta), got shape {pose.shape}")
        if time < self._time:
            raise InputError(
                f"time: scans must not go back in time ({time} after {self._time}); "
                "call reset() for a new episode"
            )
        self._time = float(time)
        xy_odom = robot_to_world(xy, pose)
        starts, rows = [], []
        for k, pid in enumerate(ids.tolist()):
            window = self._open.get(pid)
            if window is None or time - window[3] > self.max_gap:
                self._open[pid] = (time, xy[k], pose, time, xy_odom[k])
                continue
            t0, start_xy, start_pose, last_t, last_xy = window
            end = t0 + self.dt
            if time + 1e-9 < end:
                self._open[pid] = (t0, start_xy, start_pose, time, xy_odom[k])
                continue
            u = 1.0 if time == last_t else (end - last_t) / (time - last_t)
            end_odom = last_xy + u * (xy_odom[k] - last_xy)
            end_robot = world_to_robot(end_odom[None, :], start_pose)[0]
            d = end_robot - start_xy
            starts.append(t0)
            rows.append((start_xy[0], start_xy[1], np.hypot(*d), np.arctan2(d[1], d[0])))
            # The next window starts at this scan: where this one ended when the scans
            # line up with the windows, a scan later when the end had to be interpolated.
            self._open[pid] = (time, xy[k], pose, time, xy_odom[k])
        stale = [pid for pid, w in self._open.items() if time - w[3] > self.max_gap]
        for pid in stale:
            del self._open[pid]
        out = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
        out[:, 3] = wrap_angle(out[:, 3])
        return np.asarray(starts, dtype=np.float64), out
