"""The paper's mapping experiment: a patrolling robot builds a crowd-flow map online.

Mapping stage: the robot drives a route (the scene's patrol unless `MappingConfig.route`
names another) for `mapping_duration` seconds;
its `CrowdMapper` fuses what its tracker sees (1 s observations in the robot frame from
the experiments' `Drive`, placed in the world with the robot's true pose: mapping with a
known pose, as in the paper's mapping experiment), and records its tracker's disk
(perception range around the true pose, occlusion ignored) as watched for each step, the
map's coverage layer. Every `eval_every` seconds the robot's map is scored against the
bird's-eye ground truth so far: the same `CrowdMapper` on every pedestrian's movements.

Testing stage: the robot leaves (so it no longer disturbs the crowd) and the crowd walks on
for `testing_windows` windows of `testing_window` seconds; the final map is scored against
the ground truth of each window, which the map has never seen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from crowdmap._config import Finite, NonNegativeCount, Positive, settings
from crowdmap._files import save_figure
from crowdmap._validation import positive
from crowdmap.baseline_maps import uninformed_map
from crowdmap.errors import InputError
from crowdmap.experiments import MAPPING_DURATION
from crowdmap.experiments.drive import Drive
from crowdmap.flowmap import FlowMap
from crowdmap.mapper import CrowdMapper
from crowdmap.metrics import MapQuality, map_quality
from crowdmap.observations import robot_to_world_observations
from crowdmap.sim.birdseye import BirdsEyeCamera
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig
from crowdmap.sim.patrol import Patrol
from crowdmap.sim.scene import Scene


@settings
class MappingConfig:
    """Settings of the mapping experiment (durations in seconds, lengths in metres).

    ``route`` is the robot's waypoint loop, world frame, m (at least two points); None
    drives the scene's ``robot.patrol``.
    """

    mapping_duration: Positive = MAPPING_DURATION
    testing_window: Positive = 60.0
    testing_windows: NonNegativeCount = 2
    eval_every: Positive = 10.0
    resolution: Positive = 1.0
    patrol_speed: Positive = 0.6
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    route: tuple[tuple[Finite, Finite], ...] | None = None


@dataclass
class MappingResult:
    """Quality over time and per stage.

    Attributes
    ----------
    times : (E,)
        Evaluation instants of the mapping stage, s.
    mapping : list of MapQuality
        The robot's map against the ground truth so far, at each of `times`.
    uninformed_q : (E,)
        q, over the cells the robot mapped, of the uninformed map (all eight directions
        wherever the robot's map has modes) against the same ground truth: the floor the
        robot's ``q_covered`` must clear.
    testing : list of MapQuality
        The final map against each testing window's ground truth (empty with no windows).
    robot_map, truth_map : FlowMap
        The final robot map and the mapping stage's ground truth.
    collisions : int
        Robot contacts during the mapping stage.
    """

    times: NDArray[np.float64]
    mapping: list[MapQuality]
    uninformed_q: NDArray[np.float64]
    testing: list[MapQuality]
    robot_map: FlowMap
    truth_map: FlowMap
    collisions: int

    def curve(self, name: str) -> NDArray[np.float64]:
        """One `MapQuality` field over the mapping stage, shape (E,)."""
        return np.asarray([getattr(m, name) for m in self.mapping])

    def summary(self) -> dict[str, object]:
        """Per-stage numbers for JSON.

        ``*_q_hat`` and ``*_q`` average over every ground-truth cell with flow (cells the
        robot never mapped count 0, so they grow with coverage); ``*_covered`` average
        over the cells the robot mapped; ``mapping_*`` is the end of the mapping stage,
        ``testing_*`` the mean over the testing windows.
        """
        out: dict[str, object] = {}
        for name in ("q_hat", "q", "coverage", "q_hat_covered", "q_covered"):
            out[f"mapping_{name}"] = float(getattr(self.mapping[-1], name))
            if self.testing:
                values = [getattr(t, name) for t in self.testing]
                out[f"testing_{name}"] = float(np.mean(values))
        out["uninformed_q_covered"] = float(self.uninformed_q[-1])
        out["mapped_cells"] = int(np.sum(self.robot_map.n_modes > 0))
        out["truth_cells"] = int(np.sum(self.truth_map.n_modes > 0))
        out["collisions"] = self.collisions
        out["curve"] = {
            "t": self.times.tolist(),
            "q_hat": self.curve("q_hat").tolist(),
            "q": self.curve("q").tolist(),
            "q_hat_covered": self.curve("q_hat_covered").tolist(),
            "coverage": self.curve("coverage").tolist(),
        }
        return out


def run_mapping(
    scene: Scene,
    seed: int,
    config: MappingConfig | None = None,
    progress: Callable[[float], None] | None = None,
    camera: BirdsEyeCamera | None = None,
) -> MappingResult:
    """Run the mapping experiment once.

    Parameters
    ----------
    scene
        Needs a ``robot.patrol`` route (or at least two robot starts to patrol between)
        unless ``config.route`` is given.
    seed
        Episode seed.
    config
        Durations and settings.
    progress
        Called with the simulated time after every simulated second.
    camera
        What the truth map (``truth_map``) records during the mapping run: by default
        every pedestrian (``BirdsEyeCamera(dt=1.0)``); the testing windows always record
        everyone.
    """
    cfg = config or MappingConfig()
    positive(cfg.mapping_duration, "mapping_duration")
    if cfg.testing_windows < 0:
        raise InputError(f"testing_windows: expected >= 0, got {cfg.testing_windows}")
    positive(cfg.eval_every, "eval_every")
    episode = CrowdEpisode(scene, cfg.episode, lidar=False)  # mapping reads no scan
    obs, truth = episode.reset(seed=seed)
    route = cfg.route or scene.robot.patrol or [s[:2] for s in scene.robot.starts]
    patrol = Patrol(route, speed=cfg.patrol_speed)
    extent = scene.bounds

    def new_mapper() -> CrowdMapper:
        return CrowdMapper(resolution=cfg.resolution, extent=extent, seed=seed)

    robot_mapper, truth_mapper = new_mapper(), new_mapper()
    drive = Drive({}, obs.odometry)
    if camera is None:
        camera = BirdsEyeCamera(dt=1.0)
    camera.add(truth)
    dt = episode.dt
    steps = round(cfg.mapping_duration / dt)
    per_second = round(1 / dt)
    pending: list[NDArray[np.float64]] = []
    eval_steps = max(1, round(cfg.eval_every / dt))
    times: list[float] = []
    mapping: list[MapQuality] = []
    qu: list[float] = []
    collisions = 0
    for k in range(1, steps + 1):
        obs, truth = episode.step(patrol.command(truth.robot_pose))
        collisions += len(truth.collisions)
        # Coverage: the tracker's disk around the true pose (the pose the map is built in)
        # was watched this step; occlusion by walls and people is ignored.
        robot_mapper.watch(truth.robot_pose[:2], cfg.episode.sensors.perception_range, dt)
        movements = drive.step(obs).movements
        if movements.size:
            pending.append(robot_to_world_observations(movements, truth.robot_pose))
        if k % per_second == 0:  # fuse once a second: partial_fit has a per-call cost
            if pending:
                robot_mapper.partial_fit(np.concatenate(pending))
                pending.clear()
            truth_mapper.partial_fit(camera.add(truth))
        if k % eval_steps == 0 and robot_mapper.n_observations_ and truth_mapper.n_observations_:
            robot_map, truth_map = robot_mapper.flow_map(), truth_mapper.flow_map()
            if np.any(truth_map.n_modes > 0):
                times.append(obs.time)
                mapping.append(map_quality(robot_map, truth_map))
                qu.append(map_quality(uninformed_map(robot_map), truth_map).q_covered)
        if progress is not None and k % per_second == 0:
            progress(obs.time)
    if pending:
        robot_mapper.partial_fit(np.concatenate(pending))
    if not mapping:
        raise InputError(
            "the mapping stage produced no evaluation (too short, or the robot saw nobody); "
            f"use a mapping duration of at least {cfg.eval_every:g} s"
        )
    robot_map, truth_map = robot_mapper.flow_map(), truth_mapper.flow_map()

    episode.park_robot()
    testing: list[MapQuality] = []
    window_steps = round(cfg.testing_window / dt)
    for w in range(cfg.testing_windows):
        window_mapper = new_mapper()
        camera = BirdsEyeCamera(dt=1.0)
        for j in range(window_steps + 1):
            obs, truth = episode.step(np.zeros(2))
            window_mapper.partial_fit(camera.add(truth))
            if progress is not None and j % round(1 / dt) == 0:
                progress(obs.time)
        testing.append(map_quality(robot_map, window_mapper.flow_map()))
        del w  # windows are consecutive; only their count matters
    return MappingResult(
        times=np.asarray(times),
        mapping=mapping,
        uninformed_q=np.asarray(qu),
        testing=testing,
        robot_map=robot_map,
        truth_map=truth_map,
        collisions=collisions,
    )


def config_dict(config: MappingConfig) -> dict[str, object]:
    """The configuration as plain JSON-serialisable data."""
    return asdict(config)


def save_figures(result: MappingResult, out_dir: Path, title: str) -> list[Path]:
    """The quality-vs-time curve (both stages) and the testing loss heatmap, as PNGs."""
    from matplotlib.figure import Figure

    from crowdmap.plotting import plot_loss_heatmap

    out_dir.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.add_subplot()
    t = result.times
    ax.plot(t, result.curve("q_hat_covered"), label="q̂ on mapped cells", color="tab:blue")
    ax.plot(t, result.curve("q_covered"), label="q on mapped cells", color="tab:green")
    ax.plot(
        t, result.curve("q_hat"), label="q̂ on all cells (unmapped = 0)", color="tab:blue", ls="--"
    )
    ax.plot(t, result.curve("coverage"), label="coverage", color="0.5", ls=":")
    ax.plot(
        t, result.uninformed_q, label="uninformed map, q on mapped cells", color="tab:red", lw=0.8
    )
    end = t[-1] if t.size else 0.0
    width = np.diff(t).mean() if t.size > 1 else 10.0
    for k, test in enumerate(result.testing):
        x = end + (k + 1) * width
        ax.plot([x], [test.q_hat_covered], "o", color="tab:blue")
        ax.plot([x], [test.q_covered], "o", color="tab:green")
    ax.axvline(end, color="black", lw=0.8)
    ax.text(end, 1.01, " testing", va="bottom")
    ax.text(0, 1.01, "mapping", va="bottom")
    ax.set_xlabel("time (s); dots: testing windows")
    ax.set_ylabel("quality")
    ax.set_ylim(0, 1.05)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title)
    curve = out_dir / "mapping_quality.png"
    save_figure(fig, curve, dpi=120)
    if not result.testing:
        return [curve]
    heat = out_dir / "testing_loss.png"
    loss = plot_loss_heatmap(
        result.testing[-1].loss,
        result.truth_map.grid,
        title=f"{title}: loss 1 - q̂ of the final map, last testing window",
        unmapped=result.testing[-1].unmapped,
    )
    save_figure(loss, heat, dpi=120)
    return [curve, heat]
