"""A gymnasium environment: a robot crossing one of the simulated crowds to a goal.

Importing this module registers ``crowdmap/CrowdNav-v0``::

    import gymnasium as gym
    import crowdmap.gym  # noqa: F401 (registers the environment)

    env = gym.make("crowdmap/CrowdNav-v0", scene="fountain", localizer="ground-truth")
    obs, info = env.reset(seed=0)

It is built on the experiments' episode (`crowdmap.sim.episode.CrowdEpisode`) and drive
loop (`crowdmap.experiments.drive.Drive`), with the navigation experiment's rules:

- **Action**: the desired velocity (vx, vy) in the robot frame (x forward, y left), m/s,
  clipped to the robot's speed. The robot's reactive layer (ORCA by default,
  ``config.episode.engine.robot``; ``"dummy"`` hands the policy the raw drive) and its
  differential drive then do what they can.
- **Observation** (a `gymnasium.spaces.Dict` of float32 boxes and an int8 mask; everything
  the robot could know, nothing it could not): ``pose``, the localizer's estimate (x m,
  y m, theta rad, world frame); ``position_std``, its position uncertainty, m (0 for
  ``ground-truth``);
  ``goal``, the goal in the estimated robot frame, m; ``velocity``, the odometry's
  (forward m/s, turn rad/s) over the last step; ``people``, the ``max_people`` nearest
  tracked people in the robot frame, m, zero-padded, with ``people_mask`` (1 where a slot
  holds a person); with ``lidar=True``, ``scan``, the lidar ranges, m; with
  ``path=True``, ``path``, the next ``path_points`` points of an A* (shortest) plan from
  the start, 0.5 m apart, in the estimated robot frame (repeating its last point); with
  ``flow=True``, ``flow``, the flow map around the robot: on a ``flow_size`` x
  ``flow_size`` grid of 1 m spacing centred on the estimate and aligned with its
  heading, the mean velocity (vx, vy) m/s of each cell's strongest mode, in the robot
  frame (0 where the map has none).
- **Termination**: the true position within ``config.goal_tolerance`` of the goal
  (``info["outcome"] == "goal"``), a collision (``"collision-pedestrian"``, ...) or a
  localizer that reports a non-finite pose or uncertainty (``"localizer failed"``; the
  observation keeps its last finite estimate) or a robot behaviour that drives the robot
  to a non-finite pose (``"controller failed"``; the observation is the last one);
  **truncation**: the navigation experiment's timeout, ``max(config.min_timeout,
  config.timeout_per_metre x the start-goal distance)`` (``"timeout"``).
- **Reward**: the sum of the terms in ``info["reward_terms"]`` (weights `RewardWeights`):
  ``progress``, the decrease of the true distance to the goal this step, m, times its
  weight; ``goal`` and ``collision``, once, at the end; ``step``, a cost per step. Pass
  ``reward=`` a function of those terms to replace the sum.

The same seed gives the same episode. ``reset(seed, options)`` takes ``options={"task":
i}`` to choose the scene's task i and ``"crowd_seed"`` to choose the crowd (otherwise both
are drawn from the environment's generator): the navigation experiment's run with that
task and crowd seed meets the same crowd (`crowdmap.experiments.navigation.run_policy`).
The ``crowd`` localizer and the ``flow`` observation need the robot's flow map: pass
``flow_map``, or the environment builds it once, at construction, with the navigation
experiment's mapping run along the tasks (`mapping_stage`, crowd seed ``map_seed``),
which takes about a minute of computing (two mapping runs, see `navigation_route`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from crowdmap._config import Finite, settings
from crowdmap.errors import InputError, SimulationError
from crowdmap.experiments.drive import GROUND_TRUTH, Drive
from crowdmap.experiments.navigation import (
    NAV_LOCALIZERS,
    NavigationConfig,
    mapping_stage,
    navigation_localizer,
    navigation_map,
    position_std,
    scene_costmap,
)
from crowdmap.flowmap import FlowMap
from crowdmap.geometry import world_to_robot
from crowdmap.localization.localizer import Localizer
from crowdmap.planning.planners import make_planner
from crowdmap.sim.episode import CrowdEpisode, Truth
from crowdmap.sim.scene import Scene, load_scene

ENV_ID = "crowdmap/CrowdNav-v0"


@settings
class RewardWeights:
    """Weights of the reward terms (see the module docstring).

    Attributes
    ----------
    progress
        Per metre of true distance to the goal gained.
    goal
        Once, on reaching the goal.
    collision
        Once, on a collision (negative: a penalty).
    step
        Every step (negative: a cost of time).
    """

    progress: Finite = 1.0
    goal: Finite = 10.0
    collision: Finite = -10.0
    step: Finite = -0.01


class CrowdNavEnv(gymnasium.Env[dict[str, NDArray[Any]], NDArray[np.float32]]):
    """Navigate a simulated crowd to a goal (see the module docstring).

    Parameters
    ----------
    scene
        A built-in scene name or a scene YAML file, or a `Scene`.
    localizer
        Whose pose estimate the policy sees: one of `NAV_LOCALIZERS`.
    lidar, path, flow
        Add the lidar scan, the planned path or the local flow map to the observation.
    max_people
        People slots in the observation.
    path_points, flow_size
        Points of the ``path`` observation; side of the ``flow`` grid (odd).
    config
        The navigation experiment's settings (episode, filter, tolerances, timeouts).
    flow_map
        The robot's flow map as mapped (built when needed and not given); the
        environment navigates on it smoothed when ``config.borrow_neighbours``, as the
        navigation experiment does (`navigation_map`).
    map_seed
        Crowd seed of the mapping run that builds it.
    weights, reward
        The reward terms' weights; a function of the terms replacing their sum.
    render_mode
        None or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium's)

    def __init__(
        self,
        scene: str | Path | Scene = "fountain",
        localizer: str = GROUND_TRUTH,
        lidar: bool = False,
        path: bool = False,
        flow: bool = False,
        max_people: int = 20,
        path_points: int = 8,
        flow_size: int = 9,
        config: NavigationConfig | None = None,
        flow_map: FlowMap | None = None,
        map_seed: int = 1000,
        weights: RewardWeights | None = None,
        reward: Callable[[Mapping[str, float]], float] | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        if not self.scene.robot.tasks:
            raise InputError(f"scene {self.scene.name!r} has no robot tasks (robot.tasks)")
        if localizer not in NAV_LOCALIZERS:
            raise InputError(
                f"localizer: expected one of {', '.join(NAV_LOCALIZERS)}, got {localizer!r}"
            )
        for name, value, low in (
            ("max_people", max_people, 1),
            ("path_points", path_points, 1),
            ("flow_size", flow_size, 1),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise InputError(f"{name}: expected an integer >= {low}, got {value!r}")
        if flow_size % 2 == 0:
            raise InputError(f"flow_size: expected an odd number, got {flow_size}")
        if render_mode not in (None, "rgb_array"):
            raise InputError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.localizer_name = localizer
        self.config = config or NavigationConfig()
        self.weights = weights or RewardWeights()
        self.reward_fn = reward
        self.render_mode = render_mode
        self.max_people, self.path_points, self.flow_size = max_people, path_points, flow_size
        self._lidar, self._path, self._flow = bool(lidar), bool(path), bool(flow)
        if flow_map is None and (localizer == "crowd" or flow):
            flow_map = mapping_stage(self.scene, map_seed, self.config)
        # the map the robot navigates on, smoothed as in the navigation experiment
        self.flow_map = navigation_map(flow_map, self.config)
        self._episode = CrowdEpisode(
            self.scene, self.config.episode, lidar=lidar or localizer == "amcl"
        )
        self.observation_space: spaces.Dict = self._make_observation_space()  # type: ignore[assignment]
        speed = self.scene.robot.max_speed
        self.action_space = spaces.Box(-speed, speed, shape=(2,), dtype=np.float32)
        self._planner = (
            make_planner("astar-shortest", scene_costmap(self.scene, None, self.config), snap=True)
            if path
            else None
        )
        self._loc: Localizer | None = None
        self._drive: Drive | None = None

    # ---------------------------------------------------------------- spaces

    def _make_observation_space(self) -> spaces.Dict:
        x0, y0, x1, y1 = self.scene.bounds
        span = float(math.hypot(x1 - x0, y1 - y0))
        self._span = span  # the people and std bounds
        self._pose_bounds = (
            np.array([x0 - span, y0 - span, -math.pi]),
            np.array([x1 + span, y1 + span, math.pi]),
        )
        f32 = np.float32
        box = {
            "pose": spaces.Box(
                np.array([x0 - span, y0 - span, -math.pi], f32),
                np.array([x1 + span, y1 + span, math.pi], f32),
                dtype=f32,
            ),
            "position_std": spaces.Box(0.0, span, shape=(1,), dtype=f32),
            "goal": spaces.Box(-3 * span, 3 * span, shape=(2,), dtype=f32),
            # forward speed m/s and turn rate rad/s, with room for odometry noise
            "velocity": spaces.Box(-10.0, 10.0, shape=(2,), dtype=f32),
            "people": spaces.Box(-span, span, shape=(self.max_people, 2), dtype=f32),
            "people_mask": spaces.MultiBinary(self.max_people),
        }
        if self._lidar:
            reach = self.config.episode.engine.lidar_range
            box["scan"] = spaces.Box(0.0, reach, shape=self._episode.lidar_angles.shape, dtype=f32)
        if self._path:
            box["path"] = spaces.Box(-3 * span, 3 * span, shape=(self.path_points, 2), dtype=f32)
        if self._flow:
            n = self.flow_size
            box["flow"] = spaces.Box(-10.0, 10.0, shape=(n, n, 2), dtype=f32)
        return spaces.Dict(box)

    # ---------------------------------------------------------------- episode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Start an episode (see the module docstring); ``options={"task": i}``."""
        super().reset(seed=seed)
        tasks = self.scene.robot.tasks
        opts = dict(options or {})
        task = opts.pop("task", None)
        crowd_seed = opts.pop("crowd_seed", None)
        if opts:
            raise InputError(f"options: expected 'task' and 'crowd_seed' only, got {sorted(opts)}")
        if task is None:
            task = int(self.np_random.integers(len(tasks)))
        if isinstance(task, bool) or not isinstance(task, int | np.integer):
            raise InputError(f"options['task']: expected an integer, got {task!r}")
        if not 0 <= int(task) < len(tasks):
            raise InputError(
                f"options['task']: scene {self.scene.name!r} has {len(tasks)} tasks, got {task}"
            )
        self.task = int(task)
        if crowd_seed is None:
            crowd_seed = int(self.np_random.integers(2**31 - 1))
        elif isinstance(crowd_seed, bool) or not isinstance(crowd_seed, int | np.integer):
            raise InputError(f"options['crowd_seed']: expected an integer, got {crowd_seed!r}")
        crowd_seed = int(crowd_seed)
        start = np.asarray(tasks[self.task].start, dtype=np.float64)
        self.goal = np.asarray(tasks[self.task].goal, dtype=np.float64)
        obs, truth = self._episode.reset(seed=crowd_seed, start=start)
        self._loc = navigation_localizer(
            self.localizer_name, self._episode, truth.robot_pose, self.flow_map,
            self.config.filter, crowd_seed,
        )  # fmt: skip
        self._drive = Drive({self.localizer_name: self._loc}, obs.odometry)
        self._truth = truth
        self._estimate = truth.robot_pose if self._loc is None else self._loc.estimate.pose
        self._std = 0.0 if self._loc is None else position_std(self._loc.estimate.covariance)
        self._obs = obs
        self._last_odometry = obs.odometry
        self._velocity = np.zeros(2)
        self._distance = float(np.linalg.norm(truth.robot_pose[:2] - self.goal))
        self._time_limit = max(
            self.config.min_timeout, self.config.timeout_per_metre * self._distance
        )
        self._route = self._plan(start) if self._planner is not None else None
        self._progress = 0
        return self._observe(), {"task": self.task, "crowd_seed": crowd_seed}

    def step(
        self, action: NDArray[Any]
    ) -> tuple[dict[str, NDArray[Any]], float, bool, bool, dict[str, Any]]:
        """Drive one step of ``config.episode.engine.dt`` s with `action` (see the module
        docstring)."""
        if self._drive is None:
            raise InputError("step: call reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise InputError(f"action: expected a finite (vx, vy), got {action!r}")
        speed = self.scene.robot.max_speed
        norm = float(np.hypot(*a))
        if norm > speed:
            a = a * (speed / norm)
        try:
            obs, truth = self._episode.step(a)
        except SimulationError:  # as in the navigation experiment: the run ends, recorded
            terms = dict.fromkeys(("progress", "goal", "collision", "step"), 0.0)
            reward = 0.0 if self.reward_fn is None else self.reward_fn(terms)
            failed = {"reward_terms": terms, "time": self._truth.time}
            failed["outcome"] = "controller failed"
            return self._observe(), float(reward), True, False, failed
        dt = self._episode.dt
        estimate = self._drive.step(obs, true_pose=truth.robot_pose).estimates[self.localizer_name]
        std = 0.0 if self._loc is None else position_std(self._loc.estimate.covariance)
        broken = not (np.all(np.isfinite(estimate)) and math.isfinite(std))
        if not broken:  # a broken localizer's last finite estimate stays in the observation
            self._estimate, self._std = estimate, std
        inc = world_to_robot(obs.odometry[None, :2], self._last_odometry)[0]
        turn = math.remainder(float(obs.odometry[2] - self._last_odometry[2]), math.tau)
        self._velocity = np.array([inc[0] / dt, turn / dt])
        self._last_odometry = obs.odometry
        self._truth, self._obs = truth, obs
        distance = float(np.linalg.norm(truth.robot_pose[:2] - self.goal))
        w = self.weights
        terms = {
            "progress": w.progress * (self._distance - distance),
            "goal": 0.0,
            "collision": 0.0,
            "step": w.step,
        }
        self._distance = distance
        outcome = None
        if broken:  # as in the navigation experiment: the run ends, recorded
            outcome = "localizer failed"
        elif truth.collisions:
            outcome = f"collision-{truth.collisions[0]}"
            terms["collision"] = w.collision
        elif distance <= self.config.goal_tolerance:
            outcome = "goal"
            terms["goal"] = w.goal
        truncated = outcome is None and truth.time >= self._time_limit - 1e-9
        if truncated:
            outcome = "timeout"
        reward = sum(terms.values()) if self.reward_fn is None else self.reward_fn(terms)
        info: dict[str, Any] = {"reward_terms": terms, "time": truth.time}
        if outcome is not None:
            info["outcome"] = outcome
        terminated = outcome is not None and not truncated
        return self._observe(), float(reward), terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        """An RGB frame (H, W, 3) of the scene, the people, the robot (true pose, red;
        estimate, blue) and the goal, for ``render_mode="rgb_array"``; None otherwise."""
        if self.render_mode != "rgb_array" or self._drive is None:
            return None
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        from crowdmap.sim.render import plot_scene

        fig = plot_scene(self.scene, routes=False)
        ax = fig.axes[0]
        xy = self._truth.xy
        ax.scatter(xy[:, 0], xy[:, 1], s=8, c="0.3")
        for pose, colour in ((self._truth.robot_pose, "red"), (self._estimate, "tab:blue")):
            ax.plot(*pose[:2], "o", color=colour, ms=6)
            ax.arrow(
                float(pose[0]),
                float(pose[1]),
                0.8 * math.cos(pose[2]),
                0.8 * math.sin(pose[2]),
                color=colour,
            )
        ax.plot(*self.goal, "*", color="gold", ms=14, mec="k")
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    @property
    def truth(self) -> Truth:
        """The bird's-eye truth of the last step, for evaluation (a policy must not read
        it)."""
        return self._truth

    @property
    def estimate(self) -> NDArray[np.float64]:
        """The localizer's pose estimate (x, y, theta) after the last step, world frame."""
        return np.asarray(self._estimate, dtype=np.float64)

    def close(self) -> None:
        """Release the episode."""
        self._drive = None
        self._loc = None

    # ---------------------------------------------------------------- helpers

    def _plan(self, start: NDArray[np.float64]) -> NDArray[np.float64]:
        """The A* (shortest) path from `start` to the goal, resampled every 0.5 m."""
        assert self._planner is not None
        plan = self._planner.plan(start[:2], self.goal)
        if not plan.found:
            return np.array([start[:2]])
        xy = plan.xy
        along = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))))
        at = np.arange(0.0, along[-1], 0.5)
        route = np.column_stack((np.interp(at, along, xy[:, 0]), np.interp(at, along, xy[:, 1])))
        return np.vstack((route, xy[-1:]))

    def _observe(self) -> dict[str, NDArray[Any]]:
        est, obs = self._estimate, self._obs
        f32 = np.float32
        std = self._std
        people = np.zeros((self.max_people, 2), f32)
        mask = np.zeros(self.max_people, np.int8)
        near = np.argsort(np.hypot(obs.track_xy[:, 0], obs.track_xy[:, 1]))[: self.max_people]
        people[: near.size] = obs.track_xy[near]
        mask[: near.size] = 1
        span = self._span
        reach = 3 * span  # the goal's and the path's bounds
        out: dict[str, NDArray[Any]] = {
            "pose": np.array([est[0], est[1], math.remainder(float(est[2]), math.tau)], f32),
            "position_std": np.array([min(std, span) if math.isfinite(std) else span], f32),
            "goal": np.clip(world_to_robot(self.goal[None, :], est)[0], -reach, reach).astype(f32),
            "velocity": np.clip(self._velocity, -10.0, 10.0).astype(f32),
            "people": np.clip(people, -span, span),
            "people_mask": mask,
        }
        out["pose"] = np.clip(out["pose"], *self._pose_bounds).astype(f32)
        if self._lidar:
            out["scan"] = obs.lidar.astype(f32)
        if self._route is not None:
            out["path"] = np.clip(self._path_ahead(est), -reach, reach).astype(f32)
        if self._flow:
            out["flow"] = self._flow_around(est).astype(f32)
        return out

    def _path_ahead(self, est: NDArray[np.float64]) -> NDArray[np.float64]:
        """The next `path_points` route points from the estimate's progress, robot frame."""
        route = self._route
        assert route is not None
        window = route[self._progress : self._progress + 20]
        self._progress += int(np.argmin(np.linalg.norm(window - est[:2], axis=1)))
        ahead = route[self._progress + 1 : self._progress + 1 + self.path_points]
        if len(ahead) < self.path_points:
            pad = np.repeat(route[-1:], self.path_points - len(ahead), axis=0)
            ahead = np.vstack((ahead, pad)) if len(ahead) else pad
        return world_to_robot(ahead, est)

    def _flow_around(self, est: NDArray[np.float64]) -> NDArray[np.float64]:
        """The strongest mode's mean velocity on a robot-aligned 1 m grid, robot frame."""
        fm = self.flow_map
        assert fm is not None
        n = self.flow_size
        offsets = np.arange(n) - n // 2
        gx, gy = np.meshgrid(offsets.astype(float), offsets.astype(float), indexing="ij")
        c, s = math.cos(est[2]), math.sin(est[2])
        wx = est[0] + c * gx - s * gy
        wy = est[1] + s * gx + c * gy
        rows, cols, inside = fm.grid.cell_of(np.column_stack((wx.ravel(), wy.ravel())))
        out = np.zeros((n * n, 2))
        has = inside & (fm.n_modes[rows, cols] > 0)
        angle = fm.mode_angle[rows[has], cols[has], 0] - est[2]
        speed = np.nan_to_num(fm.mode_speed[rows[has], cols[has], 0])
        out[has] = np.column_stack((speed * np.cos(angle), speed * np.sin(angle)))
        return out.reshape(n, n, 2)


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="crowdmap.gym:CrowdNavEnv")


_register()

__all__ = ["ENV_ID", "CrowdNavEnv", "RewardWeights"]
