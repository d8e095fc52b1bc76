"""From tracks to the paper's observations, and what a robot would see of them.

An observation is one pedestrian's movement over a window of `dt` seconds,
m = [x, y, l, theta]: start position (metres, world frame), distance walked (metres) and
direction of the displacement (radians, (-pi, pi]). Arrays of observations have shape
(N, 4) with these columns.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.geometry import world_to_robot, wrap_angle
from crowdmap.tracks import Tracks

#: Column order of an observation array.
COLUMNS = ("x", "y", "l", "theta")

# Window ends may fall this close past a track's last sample (float round-off in times).
_TIME_EPS = 1e-9


def observations_from_tracks(
    tracks: Tracks,
    dt: float = 1.0,
    stride: float | None = None,
    start: float | None = None,
    until: float | None = None,
) -> NDArray[np.float64]:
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

    Returns
    -------
    ndarray, shape (N, 4)
        Columns x, y (metres, window start), l (metres walked in `dt`), theta (rad).
        Ordered by track id, then start time. A window with l = 0 has theta = 0.
    """
    dt = positive(dt, "dt")
    stride = dt if stride is None else positive(stride, "stride")
    lo = -np.inf if start is None else float(start)
    hi = np.inf if until is None else float(until)
    out = []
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
    if not out:
        return np.empty((0, 4))
    obs = np.concatenate(out)
    obs[:, 3] = wrap_angle(obs[:, 3])
    return obs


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
    return out
