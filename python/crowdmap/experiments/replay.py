"""Localization on real recorded crowds: a virtual robot walks a recorded pedestrian's path
(`replay_localize`), or a real robot's bag is localized again (`replay_bag`).

After time `start`, the robot follows one recorded pedestrian's track (its pose: the track's
positions, its heading: the direction of travel). It sees the other recorded pedestrians
within its perception range (no occlusion, exact positions), builds 1 s robot-frame
observations from them with its own odometry (`LocalObservations`), and gets that odometry
from its true motion with wheel-odometry noise. CrowdLocalizer (a `ParticleFilter` with the
`FlowMatchingModel`) then localizes against a flow map built from the recording before
`start`; pure odometry is the baseline.

A bag's robot (`replay_bag`) needs none of that: its odometry and the people its tracker
saw are in the bag, and its true pose if a simulator or motion capture recorded one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._config import Finite, Flag, Positive, Share, settings
from crowdmap.datasets.rosbag import BagRecording
from crowdmap.errors import InputError
from crowdmap.experiments.drive import Drive
from crowdmap.flowmap import FlowMap
from crowdmap.geometry import interpolate_poses, world_to_robot, wrap_angle
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.localizer import FilterConfig, Localizer, make_localizer
from crowdmap.localization.particle_filter import free_cell_sampler
from crowdmap.metrics import trajectory_errors
from crowdmap.sim.episode import Observation
from crowdmap.sim.sensors import OdometryNoise, WheelOdometry
from crowdmap.tracks import Tracks


@settings
class ReplayConfig:
    """Settings of a replay (metres, seconds, radians)."""

    perception_range: Positive = 5.0
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    filter: FilterConfig = field(default_factory=FilterConfig)
    score: Literal["mixture", "calibrated", "paper"] = "mixture"
    floor: Share | None = None
    empty: Finite = 0.0
    presence: Flag = False
    min_duration: Positive = 20.0


@dataclass(frozen=True)
class ReplayResult:
    """Errors over the replayed trajectory.

    Attributes
    ----------
    track_id : int or None
        The recorded pedestrian the robot followed (None: a bag's own robot).
    time : (T,)
        Step times, s.
    truth, odometry, crowd : (T, 3)
        True poses (None for a bag without truth), the odometry's (in the map's frame, from
        the start pose) and CrowdLocalizer's.
    """

    track_id: int | None
    time: NDArray[np.float64]
    truth: NDArray[np.float64] | None
    odometry: NDArray[np.float64]
    crowd: NDArray[np.float64]

    def errors(self, method: str) -> dict[str, float]:
        """`crowdmap.metrics.trajectory_errors` of ``"odometry"`` or ``"crowd"``.

        Raises
        ------
        InputError
            Without truth.
        """
        if self.truth is None:
            raise InputError("the replay has no truth to measure errors against")
        return trajectory_errors(getattr(self, method), self.truth)


def pick_track(tracks: Tracks, start: float, min_duration: float) -> int:
    """The pedestrian who walks the farthest after `start`, among those in view for at
    least `min_duration` seconds (a standing person would not move the robot; ties go to
    the lowest id)."""
    best, best_walk = None, 0.0
    for pid, t, xy in tracks.split():
        after = t >= start
        if np.count_nonzero(after) < 2 or t[after][-1] - t[after][0] < min_duration:
            continue
        walk = float(np.sum(np.hypot(*np.diff(xy[after], axis=0).T)))
        if walk > best_walk:
            best, best_walk = pid, walk
    if best is None:
        raise InputError(
            f"{tracks.source}: no pedestrian is in view {min_duration:g} s or more after "
            f"t = {start:g} s; choose an earlier --from or a track with --track"
        )
    return int(best)


def replay_localize(
    tracks: Tracks,
    flow_map: FlowMap,
    start: float,
    track_id: int | None = None,
    config: ReplayConfig | None = None,
    seed: int = 0,
) -> ReplayResult:
    """Replay one recorded pedestrian as a robot and localize it (see the module docstring).

    Raises
    ------
    InputError
        If the track does not exist, is too short after `start`, or leaves nothing to see.
    """
    cfg = config or ReplayConfig()
    pid = pick_track(tracks, start, cfg.min_duration) if track_id is None else int(track_id)
    mine = (tracks.id == pid) & (tracks.t >= start)
    if np.count_nonzero(mine) < 3:
        raise InputError(f"track {pid}: fewer than 3 samples after t = {start:g} s")
    times, xy = tracks.t[mine], tracks.xy[mine]
    truth = np.column_stack((xy, _headings(xy)))
    others = tracks.id != pid

    wheels = WheelOdometry(cfg.odometry, seed=seed)
    odometry = np.empty_like(truth)
    odometry[0] = wheels.reset(truth[0])  # the odometry frame starts at the true start pose
    for k in range(1, len(truth)):
        odometry[k] = wheels.update(truth[k - 1], truth[k])

    seen = []
    for k, t in enumerate(times):
        at_t = others & (np.abs(tracks.t - t) < 1e-6)
        near = at_t & (np.hypot(*(tracks.xy - truth[k, :2]).T) <= cfg.perception_range)
        seen.append((tracks.id[near], world_to_robot(tracks.xy[near], truth[k])))
    crowd = _crowd_localizer(truth[0], flow_map, cfg, seed)
    estimates = _localize(times, odometry, seen, {"crowd": crowd})
    return ReplayResult(pid, times, truth, odometry, estimates["crowd"])


def replay_bag(
    recording: BagRecording,
    flow_map: FlowMap,
    start: float = 0.0,
    start_pose: ArrayLike | None = None,
    config: ReplayConfig | None = None,
    seed: int = 0,
) -> ReplayResult:
    """Localize a robot from its own recorded odometry and tracked people (a ROS 2 bag).

    The filter steps at every time a person was tracked after `start`, with the bag's
    odometry interpolated to it and the people in the robot frame (as the tracker saw them;
    `ReplayConfig.perception_range` does not apply). The odometry baseline is dead reckoning
    on the same odometry from the same start.

    Parameters
    ----------
    recording
        From `crowdmap.datasets.rosbag.read_rosbag`, with an odometry topic.
    flow_map
        The map to localize in; its frame is the frame of `start_pose` and of the truth.
    start
        Replay after this time, s (the recording's clock).
    start_pose : (3,), optional
        The robot's pose (x m, y m, yaw rad) in the map's frame at the first step; None
        takes the recording's truth there.

    Returns
    -------
    ReplayResult
        With ``track_id`` None, and ``truth`` None if the recording has none.

    Raises
    ------
    InputError
        Without odometry, without a start pose or truth, with truth that does not cover the
        replay, or with fewer than 3 steps after `start`.
    """
    cfg = config or ReplayConfig()
    odo_table, tracks = recording.odometry, recording.tracks
    if len(odo_table) < 2:
        raise InputError(f"{tracks.source}: replaying a bag needs its odometry topic")
    if recording.frame != recording.odometry_frame:
        raise InputError(
            f"{tracks.source}: the people are in {recording.frame!r}; a replay reads them in "
            f"the odometry frame {recording.odometry_frame!r}"
        )
    times = np.unique(tracks.t[(tracks.t >= start) & (tracks.t <= odo_table[-1, 0])])
    times = times[times >= odo_table[0, 0]]
    if len(times) < 3:
        raise InputError(
            f"{tracks.source}: fewer than 3 tracker messages after t = {start:g} s within "
            "the odometry"
        )
    odometry = interpolate_poses(odo_table, times)
    truth = None
    if len(recording.truth):
        table = recording.truth
        if not (table[0, 0] - 1e-6 <= times[0] and times[-1] <= table[-1, 0] + 1e-6):
            raise InputError(
                f"{tracks.source}: the truth covers {table[0, 0]:g} to {table[-1, 0]:g} s, "
                f"the replay {times[0]:g} to {times[-1]:g} s"
            )
        truth = interpolate_poses(table, times)
    if start_pose is None and truth is None:
        raise InputError(
            f"{tracks.source}: no truth topic; the robot's start pose in the map's frame is needed"
        )
    first = truth[0] if start_pose is None and truth is not None else _start(start_pose)
    # each step's detections, found by binary search in the detections sorted by time (a
    # stable sort keeps the ids in order within a time)
    order = np.argsort(tracks.t, kind="stable")
    t_sorted = tracks.t[order]
    lo = np.searchsorted(t_sorted, times - 1e-6)
    hi = np.searchsorted(t_sorted, times + 1e-6, side="right")
    seen = [
        (tracks.id[order[a:b]], world_to_robot(tracks.xy[order[a:b]], odometry[k]))
        for k, (a, b) in enumerate(zip(lo, hi, strict=True))
    ]
    localizers = {
        "odometry": make_localizer("odometry", first),
        "crowd": _crowd_localizer(first, flow_map, cfg, seed),
    }
    estimates = _localize(times, odometry, seen, localizers)
    return ReplayResult(None, times, truth, estimates["odometry"], estimates["crowd"])


def _start(pose: ArrayLike | None) -> NDArray[np.float64]:
    p = np.asarray(pose, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"start_pose: expected finite (x, y, yaw), got {pose!r}")
    return p


def _crowd_localizer(
    start_pose: NDArray[np.float64], flow_map: FlowMap, cfg: ReplayConfig, seed: int
) -> Localizer:
    """CrowdLocalizer started at `start_pose`, with the replay's filter and score."""
    model = FlowMatchingModel(
        flow_map, score=cfg.score, floor=cfg.floor, empty=cfg.empty, presence=cfg.presence
    )
    return make_localizer(
        "crowd",
        start_pose,
        cfg.filter,
        flow=model,
        random_pose=free_cell_sampler(flow_map.grid, flow_map.cell_count > 0),
        seed=seed,
    )


def _localize(
    times: NDArray[np.float64],
    odometry: NDArray[np.float64],
    seen: list[tuple[NDArray[np.int64], NDArray[np.float64]]],
    localizers: dict[str, Localizer],
) -> dict[str, NDArray[np.float64]]:
    """Each localizer's estimate (T, 3) at each step, from the odometry (T, 3) and the
    people seen at each step (ids, robot-frame positions (N, 2) m)."""
    drive = Drive(localizers, odometry[0])
    estimates = {name: np.empty_like(odometry) for name in localizers}
    for k, t in enumerate(times):
        ids, xy = seen[k]
        step = drive.step(Observation(float(t), ids, xy, np.zeros(0), odometry[k]))
        for name, pose in step.estimates.items():
            estimates[name][k] = pose
    return estimates


def _headings(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Direction of travel at each sample (central differences; held while standing)."""
    d = np.gradient(xy, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    moving = np.hypot(d[:, 0], d[:, 1]) > 0.02
    for i in range(1, len(heading)):
        if not moving[i]:
            heading[i] = heading[i - 1]
    return wrap_angle(heading)
