"""The paper's localization experiment (its Table 1): four localizers on one sensor stream.

Per scene and seed: a mapping run (`crowdmap.experiments.mapping`, seed + 1000) builds the
robot's crowd-flow map; then, in a new episode, the robot drives its patrol route for
`duration` seconds while four localizers run on the same readings:

- ``odometry``: the wheel odometry alone, placed at the true start pose;
- ``amcl``: a particle filter with the lidar likelihood field of the scene's static map;
- ``crowd``: CrowdLocalizer, the same filter with the flow-matching model;
- ``fused``: the same filter with both models (their log-likelihoods add).

Every filter starts at the true pose with the same spread and sees the same odometry.
Reported per method: mean squared position error over the trajectory (the paper's metric),
RMSE, final error, mean heading error and the share of time with an error above 1 m.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.flowmap import FlowMap
from crowdmap.geometry import robot_to_world, world_to_robot, wrap_angle
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.localization.particle_filter import ParticleFilter
from crowdmap.metrics import position_errors, trajectory_errors
from crowdmap.observations import (
    LocalObservations,
    robot_to_world_observations,
    world_to_robot_observations,
)
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig
from crowdmap.sim.occupancy import occupancy_grid
from crowdmap.sim.patrol import Patrol
from crowdmap.sim.scene import Scene

METHODS = ("odometry", "amcl", "crowd", "fused")

#: The paper's Table 1, mean squared error (m²): scene -> method -> value.
PAPER_MSE = {
    "fountain": {"odometry": 3.470, "amcl": 9.029, "crowd": 0.586},
    "canteen": {"odometry": 18.915, "amcl": 0.610, "crowd": 0.599},
    "conference": {"odometry": 6.188, "amcl": 0.105, "crowd": 0.613},
}


@dataclass(frozen=True)
class LocalizationConfig:
    """Settings (seconds, metres, radians)."""

    duration: float = 300.0
    mapping_duration: float = 300.0
    n_particles: int = 500
    filter_alpha: tuple[float, float, float, float] = (0.05, 0.05, 0.05, 0.05)
    init_std: tuple[float, float, float] = (0.3, 0.3, 0.1)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)


@dataclass(frozen=True)
class LocalizationRun:
    """One seed's trajectories: true poses and each method's estimates, shape (T, 3)."""

    time: NDArray[np.float64]
    truth: NDArray[np.float64]
    estimates: dict[str, NDArray[np.float64]]
    people_seen: NDArray[np.int64]

    def errors(self, method: str) -> dict[str, float]:
        """`crowdmap.metrics.trajectory_errors` of one method."""
        return trajectory_errors(self.estimates[method], self.truth)

    def position_error(self, method: str) -> NDArray[np.float64]:
        """One method's position error at each step, shape (T,), metres."""
        return position_errors(self.estimates[method], self.truth)


def run_localization(
    scene: Scene,
    seed: int,
    config: LocalizationConfig | None = None,
    flow_map: FlowMap | None = None,
    progress: Callable[[float], None] | None = None,
) -> LocalizationRun:
    """One localization run (see the module docstring); `flow_map` skips the mapping run."""
    cfg = config or LocalizationConfig()
    if flow_map is None:
        mapping = MappingConfig(
            mapping_duration=cfg.mapping_duration,
            testing_windows=0,
            episode=cfg.episode,
        )
        flow_map = run_mapping(scene, seed + 1000, mapping).robot_map
    episode = CrowdEpisode(scene, cfg.episode)
    obs, truth = episode.reset(seed=seed)
    grid, occupied = occupancy_grid(scene)
    lidar = LikelihoodFieldModel(
        grid, occupied, episode.lidar_angles, max_range=cfg.episode.engine.lidar_range
    )
    flow = FlowMatchingModel(flow_map)
    filters = {}
    for i, method in enumerate(METHODS[1:]):
        pf = ParticleFilter(cfg.n_particles, cfg.filter_alpha, seed=seed * 10 + i)
        pf.initialize(truth.robot_pose, cfg.init_std)
        filters[method] = pf
    start, odo_start = truth.robot_pose, obs.odometry
    patrol = Patrol(scene.robot.patrol or [s[:2] for s in scene.robot.starts])
    local = LocalObservations()
    odom_at: dict[float, NDArray[np.float64]] = {}
    steps = round(cfg.duration / episode.dt)
    times, poses, seen = [], [], []
    estimates: dict[str, list[NDArray[np.float64]]] = {m: [] for m in METHODS}
    last_odom = obs.odometry
    for k in range(1, steps + 1):
        obs, truth = episode.step(patrol.command(truth.robot_pose))
        for pf in filters.values():
            pf.predict(last_odom, obs.odometry)
        last_odom = obs.odometry
        odom_at[round(obs.time, 6)] = obs.odometry
        starts, crowd_obs = local.add(obs.time, obs.track_ids, obs.track_xy, obs.odometry)
        now = _to_now(crowd_obs, starts, odom_at, obs.odometry) if crowd_obs.size else crowd_obs
        for method, pf in filters.items():
            if not pf.wants_update:
                continue
            ll, n = np.zeros(pf.n_particles), 0
            if method in ("amcl", "fused"):
                ll, n = ll + lidar.log_likelihood(pf.particles, obs.lidar), n + lidar.n_beams
            if method in ("crowd", "fused") and len(now):
                ll, n = ll + flow.log_likelihood(pf.particles, now), n + len(now)
            if n:
                pf.update(ll, n_observations=n)
        times.append(obs.time)
        poses.append(truth.robot_pose)
        seen.append(obs.track_ids.size)
        estimates["odometry"].append(_odometry_in_world(obs.odometry, odo_start, start))
        for method, pf in filters.items():
            estimates[method].append(pf.estimate().pose)
        if progress is not None and k % round(1 / episode.dt) == 0:
            progress(obs.time)
    return LocalizationRun(
        np.asarray(times),
        np.asarray(poses),
        {m: np.asarray(v) for m, v in estimates.items()},
        np.asarray(seen),
    )


def _odometry_in_world(
    odom: NDArray[np.float64], odom_start: NDArray[np.float64], world_start: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The odometry pose moved rigidly so that its start coincides with the true start."""
    rel = world_to_robot(odom[None, :2], odom_start)
    xy = robot_to_world(rel, world_start)[0]
    return np.array([xy[0], xy[1], wrap_angle(odom[2] - odom_start[2] + world_start[2])])


def _to_now(
    obs: NDArray[np.float64],
    starts: NDArray[np.float64],
    odom_at: dict[float, NDArray[np.float64]],
    odom_now: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Observations made in the robot frame at their start, in the robot's frame now."""
    then = np.array([odom_at[round(float(t0), 6)] for t0 in starts])
    return world_to_robot_observations(robot_to_world_observations(obs, then), odom_now)


def summarize(runs: list[LocalizationRun]) -> dict[str, dict[str, float]]:
    """Mean and std over runs (seeds) of every error measure, keyed by method.

    Keys per method: ``mse``, ``rmse``, ``final_error``, ``heading_error``,
    ``share_above_1m`` (means) and the same with ``_std``.
    """
    out: dict[str, dict[str, float]] = {}
    for method in METHODS:
        rows = [r.errors(method) for r in runs]
        out[method] = {}
        for key in rows[0]:
            values = np.array([row[key] for row in rows])
            out[method][key] = float(values.mean())
            out[method][f"{key}_std"] = float(values.std(ddof=1)) if len(values) > 1 else 0.0
    return out


def save_figures(runs: list[LocalizationRun], out_dir: Path, title: str) -> list[Path]:
    """Trajectories (first seed), error vs time and error vs people seen (all seeds)."""
    from matplotlib.figure import Figure

    out_dir.mkdir(parents=True, exist_ok=True)
    colours = {"odometry": "0.5", "amcl": "tab:red", "crowd": "tab:blue", "fused": "tab:green"}
    paths = []
    fig = Figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot()
    first = runs[0]
    ax.plot(first.truth[:, 0], first.truth[:, 1], color="black", lw=2, label="true")
    for method in METHODS:
        est = first.estimates[method]
        ax.plot(est[:, 0], est[:, 1], color=colours[method], lw=1, label=method)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax.set_title(f"{title}: trajectories (first seed)")
    paths.append(out_dir / "trajectories.png")
    fig.savefig(paths[-1], dpi=110)

    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for method in METHODS:
        err = np.array([r.position_error(method) for r in runs])
        ax.plot(runs[0].time, err.mean(axis=0), color=colours[method], label=method)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"position error (m), mean of {len(runs)} seeds")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"{title}: localization error")
    paths.append(out_dir / "error_vs_time.png")
    fig.savefig(paths[-1], dpi=110)

    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    seen = np.concatenate([r.people_seen for r in runs])
    edges = np.unique(np.percentile(seen, np.linspace(0, 100, 7)).round())
    for method in METHODS:
        err = np.concatenate([r.position_error(method) for r in runs])
        bins = np.clip(np.digitize(seen, edges[1:-1]), 0, len(edges) - 2)
        means = [
            err[bins == b].mean() if np.any(bins == b) else np.nan for b in range(len(edges) - 1)
        ]
        ax.plot((edges[:-1] + edges[1:]) / 2, means, "o-", color=colours[method], label=method)
    ax.set_xlabel("pedestrians seen by the tracker")
    ax.set_ylabel("mean position error (m)")
    ax.legend(fontsize=8)
    ax.set_title(f"{title}: error against people in view")
    paths.append(out_dir / "error_vs_people.png")
    fig.savefig(paths[-1], dpi=110)
    return paths
