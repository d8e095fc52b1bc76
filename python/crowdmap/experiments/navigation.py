"""The paper's navigation experiment (its Table 2): localizers x planners in crowded scenes.

Per scene, a mapping run (`crowdmap.experiments.mapping`, its own seed) builds the robot's
crowd-flow map. Each navigation run then takes one of the scene's tasks (start pose, goal)
and a crowd seed, and drives the robot there:

    localizer estimate -> planner (costmap: static layer + flow layer [+ live layer])
    -> carrot path follower -> the robot's reactive layer (RobotControl) -> differential drive

The planner and the follower see only the localizer's estimate (``ground-truth`` is the
reference); the robot's reactive layer (`crowdmap.sim.navground_adapter.RobotControl`)
sees people and walls in its own frame. Every ``replan_period`` seconds every planner is
given the estimated pose and a live layer of the pedestrian movements the robot saw
during the last ``live_window`` seconds, placed in the world with the estimated pose
(`GridPlanner.update`: the A* planners keep their path, ``crowdplanner`` repairs its D*
Lite plan and may hand over a new one). The localizer's uncertainty slows or stops the
robot, and a robot whose estimate puts it at the goal asks its localizer for updates
before it stops for good (`LostRobot`).

A run succeeds when the true position is within ``goal_tolerance`` of the goal before the
timeout without a collision; it ends at the first collision (failure), at the timeout,
when the robot has not moved ``stuck_distance`` in ``stuck_time`` seconds (``"stuck"``,
or ``"stopped off goal"`` when it stands where its estimate says the goal is),
when the localizer reports a non-finite pose or uncertainty (``"localizer failed"``),
when the robot's reactive layer drives it to a non-finite pose (``"controller failed"``,
`crowdmap.errors.SimulationError`), or at once when no path exists (the robot stays put;
reason ``"no path"``). A start or goal inside an obstacle or off the map is refused when
the scene is loaded. Run i of a scene uses task ``i % len(tasks)`` and crowd seed
``seed + i`` for every localizer and planner, so the combinations face the same crowds.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from crowdmap._config import (
    Flag,
    NonNegative,
    Positive,
    PositiveOrInf,
    PositiveShare,
    Share,
    settings,
)
from crowdmap._extras import require
from crowdmap._files import save_figure
from crowdmap.errors import InputError, SimulationError
from crowdmap.experiments import BORROW_NEIGHBOURS, MAPPING_DURATION, MAPPING_PLANNERS
from crowdmap.experiments.drive import GROUND_TRUTH, Drive
from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.flowmap import FlowMap
from crowdmap.grid import Grid
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.localization.localizer import FilterConfig, Localizer, make_localizer
from crowdmap.mapper import borrow_from_neighbours
from crowdmap.metrics import ca_actions, position_errors, proximity
from crowdmap.observations import robot_to_world_observations
from crowdmap.planning import CarrotFollower, Costmap, CostParams, LiveFlow, make_planner
from crowdmap.planning.planners import PLANNERS
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig
from crowdmap.sim.occupancy import occupancy_grid
from crowdmap.sim.scene import Scene

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Localizers of the experiment (``ground-truth`` is the reference row).
NAV_LOCALIZERS = ("ground-truth", "amcl", "crowd")

#: The paper's Table 2: scene -> "localizer/planner" -> (success rate, #CA mean, #CA std).
PAPER_TABLE2: dict[str, dict[str, tuple[float, float, float]]] = {
    "fountain": {
        "amcl/astar-shortest": (0.92, 39.26, 11.34),
        "amcl/astar-social": (0.34, 34.38, 8.11),
        "amcl/crowdplanner": (0.52, 43.87, 12.92),
        "crowd/astar-shortest": (0.90, 54.62, 14.31),
        "crowd/astar-social": (0.86, 44.71, 15.36),
        "crowd/crowdplanner": (0.96, 40.38, 12.08),
    },
    "canteen": {
        "amcl/astar-shortest": (0.90, 36.20, 7.83),
        "amcl/astar-social": (0.86, 31.91, 8.73),
        "amcl/crowdplanner": (0.80, 40.36, 7.69),
        "crowd/astar-shortest": (0.82, 40.96, 12.92),
        "crowd/astar-social": (0.84, 30.71, 10.56),
        "crowd/crowdplanner": (0.90, 29.58, 9.64),
    },
    "conference": {
        "amcl/astar-shortest": (1.00, 22.00, 8.34),
        "amcl/astar-social": (1.00, 11.40, 6.24),
        "amcl/crowdplanner": (1.00, 19.16, 8.78),
        "crowd/astar-shortest": (0.90, 25.06, 7.44),
        "crowd/astar-social": (0.92, 11.85, 10.14),
        "crowd/crowdplanner": (0.84, 25.44, 7.68),
    },
}


@settings
class LostRobot:
    """What the robot does when its localizer is unsure where it is.

    The navigation loop reads the localizer's position uncertainty (`position_std`) at
    every step. Above `slow_std` the robot drives at `slow_speed` of its speed; above
    `stop_std` it stops and asks its localizer for a measurement update every
    `update_period` seconds (standing where it can see people and walls) until the
    uncertainty is back below `slow_std`, or for at most `max_wait` seconds, after which
    it drives on (slowly) for as long before it may stop again.

    With `confirm_arrival`, a robot whose estimate puts it within the goal tolerance also
    asks for a measurement update every `update_period` seconds, however sure its
    localizer is: it creeps to the goal and stands there below the filter's motion
    thresholds (`FilterConfig.update_min_d`), which would otherwise leave the last update
    made before it arrived in charge (nav2 asks AMCL for such no-motion updates through
    its ``request_nomotion_update`` service). If they move the estimate, the robot drives
    on to where the goal now is.

    Attributes
    ----------
    slow_std, stop_std
        Position standard deviations, m (inf turns the reaction off).
    slow_speed
        Share of the speed when unsure, in (0, 1].
    update_period
        Seconds between forced measurement updates while stopped.
    max_wait
        Longest stop, s.
    confirm_arrival
        Ask for updates while the estimate is within the goal tolerance (see above).
    """

    slow_std: PositiveOrInf = 0.5
    stop_std: PositiveOrInf = 1.0
    slow_speed: PositiveShare = 0.5
    update_period: Positive = 0.5
    max_wait: Positive = 10.0
    confirm_arrival: Flag = True

    def __post_init__(self) -> None:
        if not self.stop_std >= self.slow_std:
            raise InputError(
                f"lost.slow_std, lost.stop_std: expected 0 < slow_std <= stop_std (m), "
                f"got {self.slow_std!r}, {self.stop_std!r}"
            )


@settings
class NavigationConfig:
    """Settings (seconds, metres).

    Attributes
    ----------
    resolution
        Planning grid cell, m.
    inflation_margin
        Clearance kept from geometry beyond the robot radius, m.
    cost
        Move-cost weights (the paper's w_rc = 1, w_lc = 0.5).
    flow_only
        Plan without the static layer (the paper's extreme case): cells where nobody was
        seen are blocked.
    replan_period, live_window
        CrowdPlanner's repair period and the span of its live layer, s.
    replan_margin
        CrowdPlanner's replan hysteresis (see `crowdmap.planning.CrowdPlanner`).
    lost
        The reaction to an unsure localizer.
    stuck_time, stuck_distance
        A run in which the robot moved less than `stuck_distance` m over the last
        `stuck_time` s ends as ``"stuck"`` (boxed in by people, or frozen); an infinite
        `stuck_time` turns the check off.
    lookahead, goal_tolerance
        Carrot distance and success radius, m.
    timeout_per_metre, min_timeout
        Timeout: ``max(min_timeout, timeout_per_metre x straight-line distance)``, s.
    mapping_duration
        Length of the mapping run per planner of `mapping_planners`, s.
    mapping_planners
        The planners whose paths through the tasks the mapping run drives, one loop after
        the other (see `navigation_route`): by default the A* (social) paths, then the
        shortest ones; ``("astar-shortest",)`` drives the shortest paths only.
    borrow_neighbours
        Navigate on the map with every cell without modes given the modes of its busiest
        neighbour with modes (`crowdmap.mapper.borrow_from_neighbours`), for the planners and
        the crowd localizer alike; the map given to `run_navigation` (and stored by the
        sweep) stays as mapped. On by default (`crowdmap.experiments.BORROW_NEIGHBOURS`).
    filter
        Particle filter settings (as in the localization experiment).
    episode
        Physics and sensors.
    """

    resolution: Positive = 0.5
    inflation_margin: NonNegative = 0.3
    cost: CostParams = field(default_factory=CostParams)
    flow_only: Flag = False
    replan_period: Positive = 1.0
    live_window: Positive = 3.0
    replan_margin: Share = 0.1
    lost: LostRobot = field(default_factory=LostRobot)
    stuck_time: PositiveOrInf = 30.0
    stuck_distance: Positive = 0.5
    lookahead: Positive = 1.0
    goal_tolerance: Positive = 0.5
    timeout_per_metre: Positive = 4.0
    min_timeout: Positive = 60.0
    mapping_duration: Positive = MAPPING_DURATION
    mapping_planners: tuple[str, ...] = MAPPING_PLANNERS
    borrow_neighbours: Flag = BORROW_NEIGHBOURS
    filter: FilterConfig = field(default_factory=FilterConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def __post_init__(self) -> None:
        unknown = [p for p in self.mapping_planners if p not in PLANNERS]
        if unknown or not self.mapping_planners:
            raise InputError(
                f"NavigationConfig.mapping_planners: expected one or more of "
                f"{', '.join(PLANNERS)}, got {list(self.mapping_planners)!r}"
            )
        if self.lost.max_wait >= self.stuck_time:
            raise InputError(
                f"lost.max_wait: a stop to relocalize ({self.lost.max_wait:g} s) must be "
                f"shorter than stuck_time ({self.stuck_time:g} s), or it ends the run as stuck"
            )

    def as_dict(self) -> dict[str, object]:
        """Plain JSON-serialisable form."""
        return asdict(self)


@dataclass
class NavigationRun:
    """One run's outcome and trajectory.

    Attributes
    ----------
    localizer, planner, task, seed
        What ran.
    success, reason
        Outcome; reason is ``"goal"``, ``"collision-pedestrian"``, ``"collision-wall"``,
        ``"collision-obstacle"``, ``"timeout"``, ``"stuck"``, ``"stopped off goal"``
        (stuck where the estimate is within the goal tolerance, the truth not),
        ``"localizer failed"``, ``"controller failed"`` or ``"no path"``.
    time
        Duration of the run, s (the time to goal when successful).
    metrics
        ``path_length`` (m travelled), ``planned_length`` (m, first plan),
        ``ca_actions`` (the paper's detector), ``ca_sustained`` (the same with hysteresis
        and a minimum duration, `CA_RELEASE`, `CA_MIN_DURATION`), ``min_distance``,
        ``time_intimate``, ``time_personal``,
        ``localization_rmse`` (m), ``goal_distance`` (m from the true position to the
        goal at the end) and ``final_error`` (m from the estimate to the true position
        at the end), ``replans`` (paths replaced by the planner),
        ``slowed_time`` and ``stopped_time`` (s driven slowly or stopped because the
        localizer was unsure), ``stops`` (how often it stopped for that) and
        ``arrival_updates`` (updates it asked for while its estimate was within the goal
        tolerance, `LostRobot.confirm_arrival`).
    truth, estimate : (T, 3)
        True and estimated poses at each step.
    plan : (N, 2)
        The first plan's waypoints, world frame (empty when none).
    dt
        Step, s.
    """

    localizer: str
    planner: str
    task: int
    seed: int
    success: bool
    reason: str
    time: float
    metrics: dict[str, float]
    truth: NDArray[np.float64]
    estimate: NDArray[np.float64]
    plan: NDArray[np.float64]
    dt: float

    def record(self, with_paths: bool = False) -> dict[str, object]:
        """The run as a JSON-serialisable dict: outcome and metrics, and with `with_paths`
        the true trajectory once a second (``trajectory``) and the first plan (``plan``),
        world frame, m, rounded to mm."""
        paths: dict[str, object] = {}
        if with_paths:
            every = max(1, round(1.0 / self.dt))
            paths["trajectory"] = self.truth[::every, :2].round(3).tolist()
            paths["plan"] = self.plan.round(3).tolist()
        return {
            "localizer": self.localizer,
            "planner": self.planner,
            "task": self.task,
            "seed": self.seed,
            "success": self.success,
            "reason": self.reason,
            "time": self.time,
            **self.metrics,
            **paths,
        }


@dataclass(frozen=True)
class NavigationStep:
    """What one step of a navigation run shows, for a viewer (`run_navigation`'s
    ``on_step``).

    Attributes
    ----------
    time
        Seconds since the start.
    people : (N, 2)
        The pedestrians (truth), world frame, m.
    truth, estimate : (3,)
        The true and the estimated pose (x, y, theta).
    particles : (P, 3) or None
        The particle filter's particles (None for a localizer without them).
    path : (K, 2)
        The path the robot follows, world frame, m.
    odometry : (3,)
        The wheel odometry's pose, in its own frame (dead reckoning, for comparison).
    movements : (K, 4)
        The crowd movements the localizer was given at this step: [x, y, l, theta] in
        the robot frame now (see `crowdmap.experiments.drive.CrowdStream`).
    """

    time: float
    people: NDArray[np.float64]
    truth: NDArray[np.float64]
    estimate: NDArray[np.float64]
    particles: NDArray[np.float64] | None
    path: NDArray[np.float64]
    odometry: NDArray[np.float64]
    movements: NDArray[np.float64]


def scene_costmap(
    scene: Scene,
    flow_map: FlowMap | None,
    config: NavigationConfig | None = None,
    localizer: str | None = None,
) -> Costmap:
    """The planning costmap of a scene: its static geometry (unless ``flow_only``),
    inflated by the robot radius plus margin, and `flow_map`'s flow layer; for the
    ``crowd`` `localizer`, also the localizability layer over the tracker's range (the
    flow planners then pay ``cost.localizability_penalty`` where the crowd localizer has
    little to match)."""
    cfg = config or NavigationConfig()
    grid = Grid.from_extent(scene.bounds, cfg.resolution)
    occupancy = None if cfg.flow_only else occupancy_grid(scene)
    inflation = scene.robot.radius + cfg.inflation_margin
    # Flow-only: where nobody was seen is where the robot cannot know it may go.
    params = replace(cfg.cost, unobserved_penalty=math.inf) if cfg.flow_only else cfg.cost
    sensing = cfg.episode.sensors.perception_range if localizer == "crowd" else None
    return Costmap.build(
        grid, occupancy, flow_map, inflation=inflation, params=params, sensing_range=sensing
    )


def task_route(
    scene: Scene,
    config: NavigationConfig | None = None,
    spacing: float = 1.0,
    planner: str = "astar-shortest",
    flow_map: FlowMap | None = None,
) -> tuple[tuple[float, float], ...]:
    """A loop through every task of the scene: the path `planner` plans (by default the
    shortest, A* on the static costmap) from each task's start to its goal and on to the
    next task's start.

    The navigation experiment's mapping run drives it, so the robot maps the places it
    will be sent to: a crowd localizer has nothing to match where the map is empty (the
    scenes' patrols cover only part of the tasks, in the conference a third of them).

    Parameters
    ----------
    scene
        A scene with robot tasks.
    config
        Planning grid and inflation.
    spacing
        Distance between kept waypoints, m.
    planner
        One of `PLANNERS`, on the costmap of `flow_map` (None: the static costmap only).

    Returns
    -------
    tuple of (x, y)
        Waypoints, world frame, m.
    """
    cfg = config or NavigationConfig()
    tasks = scene.robot.tasks
    if not tasks:
        raise InputError(f"scene {scene.name!r} has no robot tasks (robot.tasks) to map")
    plnr = make_planner(planner, scene_costmap(scene, flow_map, cfg), snap=True)
    stops = [p for t in tasks for p in (t.start[:2], t.goal)]
    points: list[NDArray[np.float64]] = []
    for a, b in zip(stops, stops[1:] + stops[:1], strict=True):
        leg = plnr.plan(a, b)
        if not leg.found:
            raise InputError(f"scene {scene.name!r}: no path from {list(a)} to {list(b)}")
        points.append(leg.xy[:-1])
    xy = np.concatenate(points)
    step = np.linalg.norm(np.diff(xy, axis=0, append=xy[:1]), axis=1)
    travelled = np.concatenate(([0.0], np.cumsum(step)[:-1]))
    keep = np.flatnonzero(np.diff(np.floor(travelled / spacing), prepend=-1.0) > 0)
    return tuple((float(x), float(y)) for x, y in xy[keep])


def mapping_stage(scene: Scene, seed: int, config: NavigationConfig | None = None) -> FlowMap:
    """The robot's crowd-flow map from the mapping run of `navigation_mapping_config`."""
    cfg = config or NavigationConfig()
    return run_mapping(scene, seed, navigation_mapping_config(scene, seed, cfg)).robot_map


def navigation_route(
    scene: Scene, seed: int, config: NavigationConfig | None = None
) -> tuple[tuple[float, float], ...]:
    """The navigation map's mapping route: the loops (`task_route`) of every planner of
    ``config.mapping_planners``, one after the other.

    A planner that plans with the flow cannot plan before there is a map, so when one is
    listed a first mapping run of ``config.mapping_duration`` s along the shortest loop
    (crowd seed `seed`) builds the map it plans on. The robot thus first maps the shortest
    paths, then the places the flow planners send it to, since a map of the shortest
    paths alone has few movements in the social paths' cells. The flow planners plan
    again on the final map, and their paths may leave the loops it was mapped along.
    """
    cfg = config or NavigationConfig()
    shortest = task_route(scene, cfg)
    first: FlowMap | None = None
    if any(p != "astar-shortest" for p in cfg.mapping_planners):
        first_config = _mapping_config(cfg, shortest, cfg.mapping_duration)
        first = run_mapping(scene, seed, first_config).robot_map
    route: tuple[tuple[float, float], ...] = ()
    for planner in cfg.mapping_planners:
        if planner == "astar-shortest":
            route += shortest
        else:
            route += task_route(scene, cfg, planner=planner, flow_map=first)
    return route


def navigation_mapping_config(
    scene: Scene, seed: int, config: NavigationConfig | None = None
) -> MappingConfig:
    """The mapping settings of the navigation experiment's map (crowd seed `seed`):
    `navigation_route` (which may itself run a first mapping run) for
    ``config.mapping_duration`` s per planner, so each planner's loop is driven about as
    long as the shortest loop alone would be; no testing windows."""
    cfg = config or NavigationConfig()
    route = navigation_route(scene, seed, cfg)
    return _mapping_config(cfg, route, cfg.mapping_duration * len(cfg.mapping_planners))


def _mapping_config(
    config: NavigationConfig, route: tuple[tuple[float, float], ...], duration: float
) -> MappingConfig:
    return MappingConfig(
        mapping_duration=duration,
        testing_windows=0,
        episode=config.episode,
        route=route,
    )


def navigation_localizer(
    name: str,
    episode: CrowdEpisode,
    start: NDArray[np.float64],
    flow_map: FlowMap | None,
    config: FilterConfig,
    seed: int,
) -> Localizer | None:
    """The localizer `name` (one of `NAV_LOCALIZERS`) of a robot starting at `start`
    (x, y, theta) in `episode` (built with lidar for ``amcl``); None for ``ground-truth``.
    ``crowd`` needs the `flow_map`."""
    if name == GROUND_TRUTH:
        return None
    lidar = flow = None
    if name == "amcl":
        grid, occupied = occupancy_grid(episode.scene)
        lidar = LikelihoodFieldModel(
            grid, occupied, episode.lidar_angles, max_range=episode.config.engine.lidar_range
        )
    elif name == "crowd":
        if flow_map is None:
            raise InputError("localizer 'crowd': needs a flow map")
        flow = FlowMatchingModel(flow_map)
    return make_localizer(name, start, config, lidar, flow, seed=seed)


def position_std(covariance: NDArray[np.float64]) -> float:
    """The estimate's position uncertainty, m: the square root of the largest eigenvalue
    of the covariance's (x, y) block; NaN if the block is not finite (a broken
    localizer)."""
    block = np.asarray(covariance, dtype=np.float64)[:2, :2]
    if not np.all(np.isfinite(block)):
        return math.nan
    return float(np.sqrt(max(np.linalg.eigvalsh(0.5 * (block + block.T))[-1], 0.0)))


def navigation_map(flow_map: FlowMap | None, config: NavigationConfig) -> FlowMap | None:
    """The map the robot navigates on, given its flow map as mapped: smoothed with
    `borrow_from_neighbours` when ``config.borrow_neighbours``, else `flow_map` itself
    (None, for runs that need no map, stays None)."""
    if flow_map is None or not config.borrow_neighbours:
        return flow_map
    return borrow_from_neighbours(flow_map)


def run_navigation(
    scene: Scene,
    flow_map: FlowMap | None,
    localizer: str,
    planner: str,
    task: int,
    seed: int,
    config: NavigationConfig | None = None,
    on_step: Callable[[NavigationStep], None] | None = None,
) -> NavigationRun:
    """One navigation run (see the module docstring) on `flow_map` as mapped (None when
    neither the localizer nor the planner uses a map: ground truth or AMCL with A*
    shortest), smoothed first if the config asks (`navigation_map`); `on_step`, if
    given, sees every step (`NavigationStep`), to record or show the run."""
    cfg = config or NavigationConfig()
    if localizer not in NAV_LOCALIZERS:
        raise InputError(
            f"localizer: expected one of {', '.join(NAV_LOCALIZERS)}, got {localizer!r}"
        )
    if planner not in PLANNERS:
        raise InputError(f"planner: expected one of {', '.join(PLANNERS)}, got {planner!r}")
    tasks = scene.robot.tasks
    if not 0 <= task < len(tasks):
        raise InputError(f"task: scene {scene.name!r} has {len(tasks)} tasks, got index {task}")
    flow_map = navigation_map(flow_map, cfg)
    start_pose = np.asarray(tasks[task].start, dtype=np.float64)
    goal = np.asarray(tasks[task].goal, dtype=np.float64)
    episode = CrowdEpisode(scene, cfg.episode, lidar=localizer == "amcl")
    obs, truth = episode.reset(seed=seed, start=start_pose)
    loc = navigation_localizer(localizer, episode, truth.robot_pose, flow_map, cfg.filter, seed)
    drive = Drive({localizer: loc}, obs.odometry)
    costmap = scene_costmap(scene, flow_map, cfg, localizer)
    plnr = make_planner(planner, costmap, snap=True, replan_margin=cfg.replan_margin)
    first = plnr.plan(start_pose[:2], goal)
    timeout = max(
        cfg.min_timeout, cfg.timeout_per_metre * float(np.linalg.norm(goal - start_pose[:2]))
    )
    dt = episode.dt
    live: deque[tuple[float, NDArray[np.float64]]] = deque()
    follower = (
        CarrotFollower(first.xy, scene.robot.max_speed, cfg.lookahead) if first.found else None
    )
    reason = "no path" if follower is None else "timeout"
    estimate = truth.robot_pose if loc is None else loc.estimate.pose
    truths, estimates = [truth.robot_pose], [estimate]
    people = [truth.xy]
    replan_every = max(1, round(cfg.replan_period / dt))
    relocalize_every = max(1, round(cfg.lost.update_period / dt))
    stuck_steps = None if math.isinf(cfg.stuck_time) else max(1, round(cfg.stuck_time / dt))
    lost = _LostState(cfg.lost)
    replans, k, arrival_updates = 0, 0, 0
    while follower is not None and k * dt < timeout:
        uncertainty = 0.0 if loc is None else position_std(loc.estimate.covariance)
        if not (np.all(np.isfinite(estimate)) and math.isfinite(uncertainty)):
            reason = "localizer failed"
            break
        k += 1
        speed = lost.speed_factor(uncertainty, k * dt)
        command = follower.command(estimate) * speed
        try:
            obs, truth = episode.step(command)
        except SimulationError:
            reason = "controller failed"
            break
        confirming = cfg.lost.confirm_arrival and bool(
            np.linalg.norm(estimate[:2] - goal) <= cfg.goal_tolerance
        )
        if (speed == 0.0 or confirming) and loc is not None and k % relocalize_every == 0:
            # standing still or creeping to the goal: let the filter use what it sees
            loc.request_update()
            arrival_updates += int(confirming)
        cycle = drive.step(obs, true_pose=truth.robot_pose)
        crowd, estimate = cycle.movements, cycle.estimates[localizer]
        truths.append(truth.robot_pose)
        estimates.append(estimate)
        people.append(truth.xy)
        if on_step is not None:
            cloud = getattr(getattr(loc, "filter", None), "particles", None)
            on_step(
                NavigationStep(
                    obs.time,
                    truth.xy,
                    truth.robot_pose,
                    estimate,
                    cloud,
                    follower.path,
                    obs.odometry,
                    crowd,
                )
            )
        if truth.collisions:
            reason = f"collision-{truth.collisions[0]}"
            break
        if np.linalg.norm(truth.robot_pose[:2] - goal) <= cfg.goal_tolerance:
            reason = "goal"
            break
        if (
            stuck_steps is not None
            and k >= stuck_steps
            and np.linalg.norm(truths[-1][:2] - truths[-1 - stuck_steps][:2]) < cfg.stuck_distance
        ):
            # standing where it believes the goal is, but out of tolerance: a
            # localization failure, not a robot boxed in by people
            believes_arrived = np.linalg.norm(estimate[:2] - goal) <= cfg.goal_tolerance
            reason = "stopped off goal" if believes_arrived else "stuck"
            break
        if len(crowd):
            live.append((obs.time, robot_to_world_observations(crowd, estimate)))
        while live and live[0][0] < obs.time - cfg.live_window:
            live.popleft()
        if k % replan_every == 0:
            seen = np.concatenate([w for _, w in live]) if live else np.zeros((0, 4))
            # one movement per person and second: each is one person-second
            layer = LiveFlow.from_observations(costmap.grid, seen)
            update = plnr.update(estimate, layer)
            if update is not None and update.found:
                follower.follow(update.xy)
                replans += 1
            elif update is not None:
                reason = "no path"
                break
    tr, est = np.asarray(truths), np.asarray(estimates)
    metrics = {
        **_trajectory_metrics(tr, est, people, dt, goal),
        "planned_length": first.length if first.found else math.nan,
        "replans": float(replans),
        "slowed_time": lost.slowed_steps * dt,
        "stopped_time": lost.stopped_steps * dt,
        "stops": float(lost.stops),
        "arrival_updates": float(arrival_updates),
    }
    return NavigationRun(
        localizer,
        planner,
        task,
        seed,
        reason == "goal",
        reason,
        float(k * dt),
        metrics,
        tr,
        est,
        first.xy if first.found else np.zeros((0, 2)),
        dt,
    )


def _trajectory_metrics(
    truth: NDArray[np.float64],
    estimate: NDArray[np.float64],
    people: list[NDArray[np.float64]],
    dt: float,
    goal: NDArray[np.float64],
) -> dict[str, float]:
    """``path_length``, ``ca_actions``, ``ca_sustained``, the proximity measures,
    ``localization_rmse``,
    ``goal_distance`` and ``final_error`` of a run's true and estimated poses (T, 3), the
    people's positions at each step and the goal (x, y), m."""
    velocity = np.diff(truth[:, :2], axis=0) / dt if len(truth) > 1 else np.zeros((0, 2))
    return {
        "path_length": float(np.linalg.norm(np.diff(truth[:, :2], axis=0), axis=1).sum()),
        "ca_actions": float(ca_actions(velocity, dt)) if len(velocity) else 0.0,
        "ca_sustained": (
            float(ca_actions(velocity, dt, release=CA_RELEASE, min_duration=CA_MIN_DURATION))
            if len(velocity)
            else 0.0
        ),
        **proximity(truth[:, :2], people, dt),
        "localization_rmse": _rmse(estimate, truth),
        "goal_distance": float(np.linalg.norm(truth[-1, :2] - goal[:2])),
        "final_error": float(np.linalg.norm(estimate[-1, :2] - truth[-1, :2])),
    }


def run_policy(
    scene: Scene,
    flow_map: FlowMap | None,
    localizer: str,
    policy: Callable[[dict[str, NDArray[Any]]], ArrayLike],
    task: int,
    seed: int,
    config: NavigationConfig | None = None,
    name: str = "policy",
    **observation: Any,
) -> NavigationRun:
    """One navigation run driven by `policy` instead of a planner and path follower: the
    run of `run_navigation` with the same task and crowd seed, through the gymnasium
    environment (`crowdmap.gym.CrowdNavEnv`, which needs gymnasium), so a learned policy
    stands in Table 2 beside the planners.

    Parameters
    ----------
    scene, flow_map, localizer, task, seed, config
        As in `run_navigation` (`flow_map` may be None unless the localizer is
        ``crowd`` or the observation has ``flow``).
    policy
        Maps the environment's observation to its action, the desired robot-frame
        velocity (vx, vy), m/s.
    name
        The run's planner column.
    **observation
        The environment's observation options (``lidar``, ``path``, ``flow``, ...).

    Returns
    -------
    NavigationRun
        With the metrics of `run_navigation` (``planned_length`` NaN, ``replans`` and the
        lost-robot measures 0: the policy does its own) and an empty plan.
    """
    require("gymnasium", "gym")
    from crowdmap.gym import CrowdNavEnv

    cfg = config or NavigationConfig()
    env = CrowdNavEnv(scene, localizer=localizer, config=cfg, flow_map=flow_map, **observation)
    obs, _ = env.reset(seed=seed, options={"task": task, "crowd_seed": seed})
    truths, estimates, people = [env.truth.robot_pose], [env.estimate], [env.truth.xy]
    outcome = "timeout"
    while True:
        obs, _, terminated, truncated, info = env.step(np.asarray(policy(obs), dtype=np.float32))
        truths.append(env.truth.robot_pose)
        estimates.append(env.estimate)
        people.append(env.truth.xy)
        if terminated or truncated:
            outcome = info["outcome"]
            break
    env.close()
    dt = cfg.episode.engine.dt
    tr, est = np.asarray(truths), np.asarray(estimates)
    goal = np.asarray(scene.robot.tasks[task].goal, dtype=np.float64)
    metrics = {
        **_trajectory_metrics(tr, est, people, dt, goal),
        "planned_length": math.nan,
        "replans": 0.0,
        "slowed_time": 0.0,
        "stopped_time": 0.0,
        "stops": 0.0,
        "arrival_updates": 0.0,
    }
    return NavigationRun(
        localizer,
        name,
        task,
        seed,
        outcome == "goal",
        outcome,
        float(env.truth.time),
        metrics,
        tr,
        est,
        np.zeros((0, 2)),
        dt,
    )


def _rmse(estimate: NDArray[np.float64], truth: NDArray[np.float64]) -> float:
    """Position RMSE over the steps with a finite estimate (NaN if none)."""
    ok = np.all(np.isfinite(estimate), axis=1)
    if not ok.any():
        return math.nan
    return float(np.sqrt(np.mean(position_errors(estimate[ok], truth[ok]) ** 2)))


class _LostState:
    """The robot's reaction to its localizer's uncertainty (see `LostRobot`)."""

    def __init__(self, policy: LostRobot) -> None:
        self.policy = policy
        self.stopped_since: float | None = None
        self.resume_after = -math.inf  # no new stop before this time (after a timed-out wait)
        self.stops = self.slowed_steps = self.stopped_steps = 0

    def speed_factor(self, uncertainty: float, now: float) -> float:
        """The share of the follower's speed to drive at, given the position std (m)."""
        p = self.policy
        if self.stopped_since is not None:
            waited = now - self.stopped_since
            if uncertainty <= p.slow_std or waited >= p.max_wait:
                if waited >= p.max_wait:
                    self.resume_after = now + p.max_wait  # drive on for as long as it waited
                self.stopped_since = None
            else:
                self.stopped_steps += 1
                return 0.0
        if uncertainty > p.stop_std and now >= self.resume_after:
            self.stopped_since = now
            self.stops += 1
            self.stopped_steps += 1
            return 0.0
        if uncertainty > p.slow_std:
            self.slowed_steps += 1
            return p.slow_speed
        return 1.0


def run_experiment(
    scene: Scene,
    runs: int,
    localizers: tuple[str, ...] = NAV_LOCALIZERS,
    planners: tuple[str, ...] = PLANNERS,
    seed: int = 0,
    config: NavigationConfig | None = None,
    flow_map: FlowMap | None = None,
    progress: Callable[[NavigationRun], None] | None = None,
    on_step: Callable[[str, NavigationStep], None] | None = None,
) -> tuple[FlowMap, list[NavigationRun]]:
    """Every localizer x planner for `runs` (task, seed) pairs; the mapping run uses
    seed ``seed + 1000`` unless `flow_map` is given. `on_step` sees every step of the
    first run of each combination, with its key ``"<localizer>/<planner>"``."""
    cfg = config or NavigationConfig()
    if runs < 1:
        raise InputError(f"runs: expected at least 1, got {runs}")
    if not scene.robot.tasks:
        raise InputError(f"scene {scene.name!r} has no robot tasks (robot.tasks) to navigate")
    if flow_map is None:
        flow_map = mapping_stage(scene, seed + 1000, cfg)
    out = []
    for i in range(runs):
        for loc in localizers:
            for plan in planners:
                watch = None
                if on_step is not None and i == 0:
                    watch = partial(on_step, f"{loc}/{plan}")
                run = run_navigation(
                    scene, flow_map, loc, plan, i % len(scene.robot.tasks), seed + i, cfg, watch
                )
                out.append(run)
                if progress is not None:
                    progress(run)
    return flow_map, out


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (scipy's `binomtest`; `z` sets the
    confidence level, 1.96 for 95 %)."""
    if n == 0:
        return (math.nan, math.nan)
    level = 2 * stats.norm.cdf(z) - 1
    ci = stats.binomtest(successes, n).proportion_ci(confidence_level=level, method="wilson")
    return (float(ci.low), float(ci.high))


def mean_interval(values: NDArray[np.float64]) -> tuple[float, float]:
    """95 % Student-t interval of a mean (NaN for fewer than two values)."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) < 2:
        return (math.nan, math.nan)
    if np.all(v == v[0]):  # no spread: scipy's interval would be NaN
        return (float(v[0]), float(v[0]))
    lo, hi = stats.t.interval(0.95, len(v) - 1, loc=v.mean(), scale=stats.sem(v))
    return (float(lo), float(hi))


def _clipped_at_zero(interval: tuple[float, float]) -> tuple[float, float]:
    lo, hi = interval
    return (max(0.0, lo) if math.isfinite(lo) else lo, hi)


#: Shortest drive, m, whose #CA actions per 100 m `summarize` counts (a run that ends
#: at once, in a collision at the start, would divide by almost nothing).
MIN_DRIVEN = 1.0

#: The second #CA detector reported beside the paper's (`crowdmap.metrics.ca_actions`):
#: an action ends only when the acceleration falls below CA_RELEASE (m/s², a third below
#: the paper's 0.15) and counts only if it lasts CA_MIN_DURATION (s, the paper's 0.5 s
#: window: a single change of velocity keeps the windowed acceleration up that long), so
#: an acceleration hovering at the threshold is one action, not one per crossing. Set
#: before any run was counted with it.
CA_RELEASE = 0.10
CA_MIN_DURATION = 0.5


def summarize(records: list[dict[str, Any]]) -> dict[str, dict[str, object]]:
    """Table 2 and companions, keyed ``"<localizer>/<planner>"``.

    Per key: ``runs``, ``success_rate`` and ``success_ci`` (Wilson 95 %),
    ``ca_actions_mean``, ``ca_actions_std`` and ``ca_actions_ci`` (t 95 %, clipped at 0),
    ``ca_per_100m_mean`` and ``ca_per_100m_ci`` (#CA actions per 100 m driven, over the
    runs that drove at least `MIN_DRIVEN` m; a longer path has more chances to brake or
    turn, so this compares planners whose paths differ in length), ``ca_sustained_mean``
    and ``ca_sustained_ci`` (the second detector's count per run; NaN for records
    without it), ``collisions``
    (runs ended by one), ``collisions_people``, ``collisions_geometry``, ``timeouts``,
    ``stuck``, ``stopped_off_goal`` with ``off_goal_distance_median`` (the median true
    distance to the goal at the end of those runs, m; NaN without them or for records
    without ``goal_distance``), ``localizer_failed``, ``controller_failed``, ``no_path``,
    ``runs_with_stops`` (runs in which the robot stopped to relocalize),
    ``runs_confirming`` (runs in which it asked for updates at where it believed the goal
    was; 0 for records without ``arrival_updates``), ``stops_mean``,
    ``stopped_time_mean``, ``slowed_time_mean``, ``time_to_goal_mean`` (successful runs),
    ``path_length_mean``, ``min_distance_mean``, ``time_intimate_mean``, ``time_personal_mean``,
    ``localization_rmse_mean``.
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(f"{r['localizer']}/{r['planner']}", []).append(r)
    out: dict[str, dict[str, object]] = {}
    for key, rows in groups.items():
        n = len(rows)
        ok = [r for r in rows if r["success"]]
        reasons = [str(r["reason"]) for r in rows]
        ca = np.array([float(r["ca_actions"]) for r in rows])
        sustained = np.array([float(r["ca_sustained"]) for r in rows if "ca_sustained" in r])
        if len(sustained) < n:  # records from before the second detector
            sustained = np.zeros(0)
        off_goal = [
            float(r["goal_distance"])
            for r in rows
            if r["reason"] == "stopped off goal" and "goal_distance" in r
        ]
        per_100m = np.array(
            [
                100.0 * float(r["ca_actions"]) / float(r["path_length"])
                for r in rows
                if float(r["path_length"]) >= MIN_DRIVEN
            ]
        )

        def mean(name: str, subset: list[dict[str, Any]] = rows) -> float:
            vals = [float(r[name]) for r in subset]
            return float(np.mean(vals)) if vals else math.nan

        out[key] = {
            "runs": n,
            "success_rate": len(ok) / n,
            "success_ci": wilson_interval(len(ok), n),
            "ca_actions_mean": float(ca.mean()),
            "ca_actions_std": float(ca.std(ddof=1)) if n > 1 else 0.0,
            # a count cannot be negative: the t interval is clipped at 0
            "ca_actions_ci": _clipped_at_zero(mean_interval(ca)),
            "ca_per_100m_mean": float(per_100m.mean()) if per_100m.size else math.nan,
            "ca_per_100m_ci": _clipped_at_zero(mean_interval(per_100m)),
            "ca_sustained_mean": float(sustained.mean()) if sustained.size else math.nan,
            "ca_sustained_ci": _clipped_at_zero(mean_interval(sustained)),
            "collisions": sum(x.startswith("collision") for x in reasons),
            "collisions_people": reasons.count("collision-pedestrian"),
            "collisions_geometry": sum(
                x in ("collision-wall", "collision-obstacle") for x in reasons
            ),
            "timeouts": reasons.count("timeout"),
            "stuck": reasons.count("stuck"),
            "stopped_off_goal": reasons.count("stopped off goal"),
            "off_goal_distance_median": float(np.median(off_goal)) if off_goal else math.nan,
            "localizer_failed": reasons.count("localizer failed"),
            "controller_failed": reasons.count("controller failed"),
            "no_path": reasons.count("no path"),
            "runs_with_stops": sum(float(r.get("stops", 0.0)) > 0 for r in rows),
            "runs_confirming": sum(float(r.get("arrival_updates", 0.0)) > 0 for r in rows),
            "stops_mean": mean("stops") if all("stops" in r for r in rows) else math.nan,
            "stopped_time_mean": (
                mean("stopped_time") if all("stopped_time" in r for r in rows) else math.nan
            ),
            "slowed_time_mean": (
                mean("slowed_time") if all("slowed_time" in r for r in rows) else math.nan
            ),
            "time_to_goal_mean": mean("time", ok),
            "path_length_mean": mean("path_length"),
            "min_distance_mean": mean("min_distance"),
            "time_intimate_mean": mean("time_intimate"),
            "time_personal_mean": mean("time_personal"),
            "localization_rmse_mean": mean("localization_rmse"),
        }
    return out


PLANNER_COLOURS = {
    "astar-shortest": "tab:red",
    "astar-social": "tab:orange",
    "crowdplanner": "tab:blue",
}


def plot_trajectories(scene: Scene, records: list[dict[str, Any]]) -> Figure:
    """The planners' true trajectories (solid) and first plans (dotted) on the first seed's
    task, with the ``crowd`` localizer if it ran (else ``amcl``, else ``ground-truth``);
    `records` are `NavigationRun.record` dicts made ``with_paths``."""
    from crowdmap.sim.render import plot_scene

    seed = min(int(r["seed"]) for r in records)
    first = [r for r in records if r["seed"] == seed]
    loc = next(
        n for n in ("crowd", "amcl", "ground-truth") if any(r["localizer"] == n for r in first)
    )
    fig = plot_scene(
        scene, title=f"{scene.name}: trajectories ({loc} localization, seed {seed})", routes=False
    )
    ax = fig.axes[0]
    for r in first:
        if r["localizer"] != loc:
            continue
        c = PLANNER_COLOURS.get(str(r["planner"]), "black")
        if r["plan"]:
            plan = np.asarray(r["plan"])
            ax.plot(plan[:, 0], plan[:, 1], color=c, lw=0.8, ls=":")
        xy = np.asarray(r["trajectory"])
        ax.plot(xy[:, 0], xy[:, 1], color=c, lw=2, label=f"{r['planner']} ({r['reason']})")
        ax.plot(*xy[0], "ko")
    ax.legend(fontsize=8, loc="upper right")
    return fig


def plot_success(summaries: dict[str, dict[str, dict[str, Any]]], title: str) -> Figure:
    """Success-rate bars with their 95 % Wilson intervals, one panel per scene (the keys of
    `summaries`, each holding `summarize` output), grouped by localizer and coloured by
    planner. Where the scene is one of the paper's, its success rate (`PAPER_TABLE2`) is
    drawn as a black diamond on the bar; an open circle marks the share of runs that ended
    where the robot's own estimate put the goal ("by estimate": successes plus runs
    stopped off goal)."""
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    # the paper's scenes in its order, then any other
    scenes = [s for s in PAPER_TABLE2 if s in summaries]
    scenes += [s for s in summaries if s not in PAPER_TABLE2]
    fig = Figure(figsize=(4.2 * len(scenes) + 1.6, 4.2), layout="constrained")
    axes = fig.subplots(1, len(scenes), sharey=True, squeeze=False)[0]
    planners = list(PLANNER_COLOURS)
    width = 0.8 / len(planners)
    for ax, scene in zip(axes, scenes, strict=True):
        summary = summaries[scene]
        localizers = [n for n in NAV_LOCALIZERS if any(k.startswith(f"{n}/") for k in summary)]
        localizers += sorted({k.split("/")[0] for k in summary} - set(localizers))
        for i, loc in enumerate(localizers):
            for j, planner in enumerate(planners):
                s = summary.get(f"{loc}/{planner}")
                if s is None:
                    continue
                x = i + (j - (len(planners) - 1) / 2) * width
                rate = float(s["success_rate"])
                lo, hi = s["success_ci"]
                err = [[rate - lo], [hi - rate]]
                ax.bar(x, rate, width, yerr=err, color=PLANNER_COLOURS[planner], capsize=2)
                runs = int(s["runs"])
                arrived = (rate * runs + int(s["stopped_off_goal"])) / runs
                ax.plot(x, arrived, "o", mfc="none", mec="black", ms=5)
                paper = PAPER_TABLE2.get(scene, {}).get(f"{loc}/{planner}")
                if paper is not None:
                    ax.plot(x, paper[0], "D", color="black", ms=5)
        ax.set_xticks(range(len(localizers)), localizers)
        ax.set_ylim(0.0, 1.08)
        ax.set_title(scene)
    axes[0].set_ylabel("success rate (95 % Wilson interval)")
    handles: list[Artist] = [Patch(color=PLANNER_COLOURS[p], label=p) for p in planners]
    handles += [
        Line2D([], [], ls="none", marker="D", color="black", ms=5, label="paper"),
        Line2D([], [], ls="none", marker="o", mfc="none", mec="black", ms=5, label="by estimate"),
    ]
    fig.legend(handles=handles, fontsize=7, loc="outside right upper")
    fig.suptitle(title)
    return fig


def plot_ca_actions(summaries: dict[str, dict[str, dict[str, Any]]], title: str) -> Figure:
    """#CA action bars with their 95 % intervals, one group per key of `summaries` (a
    scene name, say) holding `summarize` output; a black diamond marks the paper's mean
    (`PAPER_TABLE2`) where the scene and combination are the paper's."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(
        figsize=(max(6.0, 0.6 * sum(map(len, summaries.values())) + 2), 4.5), layout="constrained"
    )
    ax = fig.add_subplot()
    labels: list[str] = []
    tops: list[float] = []  # mean + one std of the runs: where the bars' scale ends
    highs: list[float] = []
    for group, summary in summaries.items():
        for key in sorted(summary):
            s = summary[key]
            m = float(s["ca_actions_mean"])
            lo, hi = s["ca_actions_ci"]
            err = [[m - lo], [hi - m]] if math.isfinite(lo) else None
            colour = PLANNER_COLOURS.get(key.split("/")[1], "grey")
            ax.bar(len(labels), m, yerr=err, color=colour, capsize=3)
            paper = PAPER_TABLE2.get(group, {}).get(key)
            top = m + float(s.get("ca_actions_std", 0.0))
            if paper is not None:
                ax.plot(len(labels), paper[1], "D", color="black", ms=5)
                top = max(top, paper[1])
            tops.append(top)
            highs.append(float(hi))
            labels.append(f"{group}\n{key}" if len(summaries) > 1 else key)
        labels.append("")
    cut = False
    if tops and max(tops) > 0:
        # the scale follows the runs, not an interval from a few of them, which can be
        # many times larger and would squash every bar; such intervals are cut
        ceiling = 1.5 * max(tops)
        ax.set_ylim(0.0, ceiling)
        cut = any(math.isfinite(h) and h > ceiling for h in highs)
    ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right", fontsize=7)
    note = " (intervals cut at the top)" if cut else ""
    ax.set_ylabel(f"#CA actions per run (mean, 95 % CI){note}")
    if any(PAPER_TABLE2.get(g, {}).keys() & summary.keys() for g, summary in summaries.items()):
        marker = Line2D([], [], ls="none", marker="D", color="black", ms=5, label="paper")
        ax.legend(handles=[marker], fontsize=7, loc="upper right")
    ax.set_title(title)
    return fig


def save_figures(
    scene: Scene,
    records: list[dict[str, Any]],
    summary: dict[str, dict[str, Any]],
    out_dir: Path,
) -> list[Path]:
    """`plot_trajectories`, `plot_success` and `plot_ca_actions` of one scene, as PNG files
    in `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "trajectories.png", out_dir / "success.png", out_dir / "ca_actions.png"]
    save_figure(plot_trajectories(scene, records), paths[0], dpi=110)
    save_figure(plot_success({scene.name: summary}, "success"), paths[1], dpi=110)
    title = f"{scene.name}: collision-avoidance actions"
    save_figure(plot_ca_actions({scene.name: summary}, title), paths[2], dpi=110)
    return paths
