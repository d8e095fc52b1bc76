"""Localization on real recorded crowds: a virtual robot walks a recorded pedestrian's path.

After time `start`, the robot follows one recorded pedestrian's track (its pose: the track's
positions, its heading: the direction of travel). It sees the other recorded pedestrians
within its perception range (no occlusion, exact positions), builds 1 s robot-frame
observations from them with its own odometry (`LocalObservations`), and gets that odometry
from its true motion with wheel-odometry noise. CrowdLocalizer (a `ParticleFilter` with the
`FlowMatchingModel`) then localizes against a flow map built from the recording before
`start`; pure odometry is the baseline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from crowdmap._config import Finite, Positive, Share, settings
from crowdmap.errors import InputError
from crowdmap.experiments.drive import Drive
from crowdmap.flowmap import FlowMap
from crowdmap.geometry import world_to_robot, wrap_angle
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.localizer import FilterConfig, make_localizer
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
    min_duration: Positive = 20.0


@dataclass(frozen=True)
class ReplayResult:
    """Errors over the replayed trajectory.

    Attributes
    ----------
    track_id : int
        The recorded pedestrian the robot followed.
    time : (T,)
        Step times, s.
    truth, odometry, crowd : (T, 3)
        True poses, the odometry's (in the world, from the true start) and CrowdLocalizer's.
    """

    track_id: int
    time: NDArray[np.float64]
    truth: NDArray[np.float64]
    odometry: NDArray[np.float64]
    crowd: NDArray[np.float64]

    def errors(self, method: str) -> dict[str, float]:
        """`crowdmap.metrics.trajectory_errors` of ``"odometry"`` or ``"crowd"``."""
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

    model = FlowMatchingModel(flow_map, score=cfg.score, floor=cfg.floor, empty=cfg.empty)
    crowd = make_localizer(
        "crowd",
        truth[0],
        cfg.filter,
        flow=model,
        random_pose=free_cell_sampler(flow_map.grid, flow_map.cell_count > 0),
        seed=seed,
    )
    drive = Drive({"crowd": crowd}, odometry[0])
    estimates = np.empty_like(truth)
    estimates[0] = crowd.estimate.pose
    for k, t in enumerate(times):
        at_t = others & (np.abs(tracks.t - t) < 1e-6)
        seen = at_t & (np.hypot(*(tracks.xy - truth[k, :2]).T) <= cfg.perception_range)
        reading = Observation(
            float(t),
            tracks.id[seen],
            world_to_robot(tracks.xy[seen], truth[k]),
            np.zeros(0),
            odometry[k],
        )
        estimates[k] = drive.step(reading).estimates["crowd"]
    return ReplayResult(pid, times, truth, odometry, estimates)


def _headings(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Direction of travel at each sample (central differences; held while standing)."""
    d = np.gradient(xy, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    moving = np.hypot(d[:, 0], d[:, 1]) > 0.02
    for i in range(1, len(heading)):
        if not moving[i]:
            heading[i] = heading[i - 1]
    return wrap_angle(heading)
