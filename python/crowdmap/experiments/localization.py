"""The paper's localization experiment (its Table 1): four localizers on one sensor stream.

Per scene, a mapping run (`crowdmap.experiments.mapping`, seed + 1000) builds the robot's
crowd-flow map, which every seed's run then uses (`run_localization` maps on its own only
when given no map); then, in a new episode, the robot drives its patrol route for
`duration` seconds while four localizers (``odometry``, ``amcl``, ``crowd``, ``fused``; see
`crowdmap.localization.localizer`) run on the same readings through one `Drive`.

Every filter starts at the true pose with the same spread and sees the same odometry.
Reported per method: mean squared position error over the trajectory (the paper's metric),
RMSE, final error, mean heading error and the share of time with an error above 1 m.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from crowdmap._config import Positive, Share, settings
from crowdmap._files import save_figure
from crowdmap.experiments import MAPPING_DURATION
from crowdmap.experiments.drive import Drive
from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.flowmap import FlowMap
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.localization.localizer import (
    METHODS,
    FilterConfig,
    Fusion,
    ParticleLocalizer,
    make_localizer,
)
from crowdmap.metrics import position_errors, trajectory_errors
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig
from crowdmap.sim.occupancy import occupancy_grid
from crowdmap.sim.patrol import Patrol
from crowdmap.sim.scene import Scene

#: The paper's Table 1, mean squared error (m²): scene -> method -> value.
PAPER_MSE = {
    "fountain": {"odometry": 3.470, "amcl": 9.029, "crowd": 0.586},
    "canteen": {"odometry": 18.915, "amcl": 0.610, "crowd": 0.599},
    "conference": {"odometry": 6.188, "amcl": 0.105, "crowd": 0.613},
}


@settings
class LocalizationConfig:
    """Settings (seconds, metres, radians); ``flow_score`` and ``flow_floor`` configure the
    `FlowMatchingModel` (None: the score's default floor; ``"paper"`` with floor 0 is the
    naive product of the paper's q),
    ``filter`` every particle filter and ``fusion`` the fused one."""

    duration: Positive = 300.0
    mapping_duration: Positive = MAPPING_DURATION
    filter: FilterConfig = field(default_factory=FilterConfig)
    fusion: Fusion = field(default_factory=Fusion)
    flow_score: Literal["mixture", "calibrated", "paper"] = "mixture"
    flow_floor: Share | None = None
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


@dataclass(frozen=True)
class LocalizationStep:
    """What one step of a localization run shows, for a viewer (`run_localization`'s
    ``on_step``): the time s, the pedestrians (N, 2) and the true pose (3,), world frame,
    and per method its estimate (3,) and, for the particle filters, its particles (P, 3).
    """

    time: float
    people: NDArray[np.float64]
    truth: NDArray[np.float64]
    estimates: dict[str, NDArray[np.float64]]
    particles: dict[str, NDArray[np.float64]]


def run_localization(
    scene: Scene,
    seed: int,
    config: LocalizationConfig | None = None,
    flow_map: FlowMap | None = None,
    progress: Callable[[float], None] | None = None,
    on_step: Callable[[LocalizationStep], None] | None = None,
) -> LocalizationRun:
    """One localization run (see the module docstring); `flow_map` skips the mapping run;
    `on_step`, if given, sees every step (`LocalizationStep`)."""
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
    flow = FlowMatchingModel(flow_map, score=cfg.flow_score, floor=cfg.flow_floor)
    localizers = {
        method: make_localizer(
            method,
            truth.robot_pose,
            cfg.filter,
            lidar=lidar,
            flow=flow,
            fusion=cfg.fusion,
            seed=seed * 10 + max(i - 1, 0),  # amcl, crowd, fused: 0, 1, 2
        )
        for i, method in enumerate(METHODS)
    }
    drive = Drive(localizers, obs.odometry)
    patrol = Patrol(scene.robot.patrol or [s[:2] for s in scene.robot.starts])
    steps = round(cfg.duration / episode.dt)
    times, poses, seen = [], [], []
    estimates: dict[str, list[NDArray[np.float64]]] = {m: [] for m in METHODS}
    for k in range(1, steps + 1):
        obs, truth = episode.step(patrol.command(truth.robot_pose))
        now = drive.step(obs).estimates
        for method, pose in now.items():
            estimates[method].append(pose)
        if on_step is not None:
            clouds = {
                m: loc.filter.particles
                for m, loc in localizers.items()
                if isinstance(loc, ParticleLocalizer)
            }
            on_step(LocalizationStep(obs.time, truth.xy, truth.robot_pose, now, clouds))
        times.append(obs.time)
        poses.append(truth.robot_pose)
        seen.append(obs.track_ids.size)
        if progress is not None and k % round(1 / episode.dt) == 0:
            progress(obs.time)
    return LocalizationRun(
        np.asarray(times),
        np.asarray(poses),
        {m: np.asarray(v) for m, v in estimates.items()},
        np.asarray(seen),
    )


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
    save_figure(fig, paths[-1], dpi=110)

    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for method in METHODS:
        err = np.array([r.position_error(method) for r in runs])
        ax.plot(runs[0].time, err.mean(axis=0), color=colours[method], label=method)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(
        "position error (m)" if len(runs) == 1 else f"position error (m), mean of {len(runs)} seeds"
    )
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"{title}: localization error")
    paths.append(out_dir / "error_vs_time.png")
    save_figure(fig, paths[-1], dpi=110)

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
    save_figure(fig, paths[-1], dpi=110)
    return paths
