"""Navigation runs end to end on tiny scenes, and the Table 2 summary."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import pytest
from _cli import crowdmap
from crowdmap.errors import InputError
from crowdmap.experiments.navigation import (
    LostRobot,
    NavigationConfig,
    NavigationStep,
    _LostState,
    position_std,
    run_experiment,
    run_navigation,
    scene_costmap,
    summarize,
    task_route,
    wilson_interval,
)
from crowdmap.flowmap import FlowMap
from crowdmap.grid import Grid
from crowdmap.localization.localizer import DeadReckoning, FilterConfig
from crowdmap.localization.particle_filter import Estimate
from crowdmap.observations import robot_to_world_observations
from crowdmap.sim.scene import parse_scene
from crowdmap.sim.sensors import OdometryNoise

if TYPE_CHECKING:
    from matplotlib.axes import Axes

EMPTY = """
name: empty-test
bounds: [0, 0, 20, 10]
walls:
  - [[0, 0], [20, 0], [20, 10], [0, 10], [0, 0]]
obstacles:
  - {name: box, circle: {center: [10, 5], radius: 1.5}}
pedestrians:
  - name: walker
    count: 1
    speed: {mean: 0.5, std: 0.0, min: 0.5, max: 0.5}
    route:
      loop: [[14, 8.5], [18, 8.5]]
      width: 0
robot:
  starts: [[2, 5, 0]]
  tasks:
    - {start: [2, 5, 0], goal: [17, 5]}
  patrol: [[4, 2], [16, 2], [16, 8], [4, 8]]
"""

SPLIT = (
    EMPTY.replace("name: empty-test", "name: split-test")
    .replace("walls:\n", "walls:\n  - [[12, 0], [12, 10]]\n")
    .replace("  patrol: [[4, 2], [16, 2], [16, 8], [4, 8]]\n", "")
)

FAST = NavigationConfig(filter=FilterConfig(n_particles=100), min_timeout=60.0)


def _blank_map(bounds: tuple[float, float, float, float]) -> FlowMap:
    grid = Grid.from_extent(bounds, 1.0)
    shape = (*grid.shape, 1)
    nan = np.full(shape, np.nan)
    return FlowMap(grid, nan, nan, nan, np.zeros(shape, np.int64), np.zeros(grid.shape, np.int64))


@pytest.mark.parametrize("planner", ["astar-shortest", "crowdplanner"])
def test_short_run_reaches_the_goal_around_an_obstacle(planner: str) -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    run = run_navigation(scene, _blank_map(scene.bounds), "ground-truth", planner, 0, 1, FAST)
    assert run.success and run.reason == "goal"
    assert np.linalg.norm(run.truth[-1, :2] - [17, 5]) <= 0.5
    assert run.metrics["goal_distance"] == pytest.approx(
        np.linalg.norm(run.truth[-1, :2] - [17, 5])
    )
    assert run.metrics["final_error"] == 0.0  # the true pose
    assert run.metrics["path_length"] > 15.0  # it went around the box, not through it
    assert np.all(np.hypot(run.truth[:, 0] - 10, run.truth[:, 1] - 5) > 1.5)
    assert run.time < 60.0
    if planner == "astar-shortest":
        assert run.metrics["replans"] == 0  # an A* planner never hands over a new path
    assert run.metrics["stops"] == 0 and run.metrics["stopped_time"] == 0


def test_a_robot_that_does_not_move_ends_stuck() -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    # nobody covers 50 m in 2 s
    cfg = replace(FAST, stuck_time=2.0, stuck_distance=50.0, lost=LostRobot(max_wait=1.0))
    run = run_navigation(
        scene, _blank_map(scene.bounds), "ground-truth", "astar-shortest", 0, 1, cfg
    )
    assert run.reason == "stuck" and not run.success
    assert run.time == pytest.approx(2.0)
    assert summarize([run.record()])["ground-truth/astar-shortest"]["stuck"] == 1


def test_lost_robot_slows_stops_and_drives_on() -> None:
    policy = _LostState(LostRobot(slow_std=0.5, stop_std=1.0, slow_speed=0.4, max_wait=2.0))
    assert policy.speed_factor(0.1, 0.0) == 1.0
    assert policy.speed_factor(0.7, 0.1) == 0.4
    assert policy.speed_factor(1.5, 0.2) == 0.0  # stops
    assert policy.speed_factor(0.8, 0.3) == 0.0  # still above slow_std: keeps standing
    assert policy.speed_factor(0.3, 0.4) == 1.0  # re-converged: drives on
    assert policy.speed_factor(1.5, 0.5) == 0.0  # lost again
    assert policy.speed_factor(1.5, 2.6) == 0.4  # waited max_wait: drives on slowly
    assert policy.speed_factor(1.5, 4.0) == 0.4  # and may not stop again for max_wait
    assert policy.speed_factor(1.5, 4.7) == 0.0
    assert policy.stops == 3
    with pytest.raises(InputError, match=r"lost\.slow_std"):
        LostRobot(slow_std=2.0, stop_std=1.0)


def test_position_std() -> None:
    assert position_std(np.diag([4.0, 1.0, 0.1])) == pytest.approx(2.0)
    assert math.isnan(position_std(np.full((3, 3), np.nan)))  # a broken localizer
    assert math.isnan(position_std(np.diag([np.inf, 1.0, 1.0])))


def test_unsure_localizer_stops_the_robot_to_relocalize() -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    # the crowd localizer on a map without flow learns nothing; its cloud spreads, and
    # with these thresholds any spread stops the robot
    lost = LostRobot(slow_std=1e-3, stop_std=1e-3, max_wait=1.0)
    cfg = replace(FAST, lost=lost)
    run = run_navigation(scene, _blank_map(scene.bounds), "crowd", "astar-shortest", 0, 1, cfg)
    assert run.metrics["stops"] >= 1 and run.metrics["stopped_time"] >= 1.0
    s = summarize([run.record()])["crowd/astar-shortest"]
    assert s["runs_with_stops"] == 1 and s["stops_mean"] == run.metrics["stops"]


def test_a_localizer_reporting_nan_ends_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    import crowdmap.experiments.navigation as nav

    real = nav.make_localizer

    def broken(*args: object, **kwargs: object) -> object:
        loc = real(*args, **kwargs)
        loc.filter.particles[:] = np.nan  # type: ignore[union-attr]
        return loc

    monkeypatch.setattr(nav, "make_localizer", broken)
    scene = parse_scene(EMPTY, "empty.yaml")
    run = run_navigation(scene, _blank_map(scene.bounds), "crowd", "astar-shortest", 0, 1, FAST)
    assert run.reason == "localizer failed" and not run.success and run.time == 0.0
    assert summarize([run.record()])["crowd/astar-shortest"]["localizer_failed"] == 1


class _ShortLocalizer:
    """Dead reckoning that believes the robot 0.8 m further along x than it is, until it is
    asked for an update (standing at what it takes for the goal, it then sees where it is:
    with exact odometry, dead reckoning is the truth)."""

    def __init__(self, start: np.ndarray) -> None:
        self.inner = DeadReckoning(start)
        self.offset = np.array([0.8, 0.0, 0.0])
        self.requests = 0

    def step(self, odometry: object, *rest: object) -> Estimate:
        self.inner.step(odometry)
        return self.estimate

    @property
    def estimate(self) -> Estimate:
        return Estimate(self.inner.estimate.pose + self.offset, np.diag([0.01, 0.01, 0.001]))

    def request_update(self) -> None:
        self.requests += 1
        self.offset = np.zeros(3)


@pytest.mark.parametrize("confirm", [True, False])
def test_a_robot_confirms_its_arrival_before_it_stops(
    monkeypatch: pytest.MonkeyPatch, confirm: bool
) -> None:
    import crowdmap.experiments.navigation as nav

    made: list[_ShortLocalizer] = []

    def short(name: str, start: np.ndarray, *args: object, **kwargs: object) -> _ShortLocalizer:
        made.append(_ShortLocalizer(start))
        return made[-1]

    monkeypatch.setattr(nav, "make_localizer", short)
    scene = parse_scene(EMPTY, "empty.yaml")
    # exact odometry: dead reckoning is the truth but for the offset
    sensors = replace(FAST.episode.sensors, odometry=OdometryNoise.none())
    cfg = replace(
        FAST,
        stuck_time=5.0,
        lost=LostRobot(max_wait=1.0, confirm_arrival=confirm),
        episode=replace(FAST.episode, sensors=sensors),
    )
    run = run_navigation(scene, _blank_map(scene.bounds), "crowd", "astar-shortest", 0, 1, cfg)
    if confirm:
        # it asked while it believed itself within 0.5 m of the goal, learnt that it was
        # short and drove on
        assert run.success and made[0].requests >= 1
        assert run.metrics["arrival_updates"] == made[0].requests
        assert summarize([run.record()])["crowd/astar-shortest"]["runs_confirming"] == 1
    else:
        assert run.reason == "stopped off goal" and made[0].requests == 0
        assert run.metrics["arrival_updates"] == 0.0
        assert 0.5 < run.metrics["goal_distance"] < 1.0


def test_each_step_shows_the_movements_the_localizer_was_given() -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    steps: list[NavigationStep] = []
    run_navigation(
        scene, _blank_map(scene.bounds), "ground-truth", "astar-shortest", 0, 1, FAST, steps.append
    )
    assert steps and all(s.movements.ndim == 2 and s.movements.shape[1] == 4 for s in steps)
    seen = [robot_to_world_observations(s.movements, s.truth) for s in steps if len(s.movements)]
    assert seen, "the robot passes within tracker range of the walker"
    world = np.concatenate(seen)
    # the one walker loops along y = 8.5 at 0.5 m/s (tracker noise 0.05 m per axis)
    assert np.all(np.abs(world[:, 1] - 8.5) < 0.5)
    assert abs(float(np.median(world[:, 2])) - 0.5) < 0.1


def test_unreachable_goal_fails_cleanly() -> None:
    scene = parse_scene(SPLIT, "split.yaml")
    run = run_navigation(
        scene, _blank_map(scene.bounds), "ground-truth", "crowdplanner", 0, 1, FAST
    )
    assert not run.success and run.reason == "no path"
    assert run.time == 0.0 and len(run.plan) == 0
    assert np.allclose(run.truth[-1, :2], [2, 5])  # the robot stayed put
    summary = summarize([run.record()])
    assert summary["ground-truth/crowdplanner"]["no_path"] == 1
    assert summary["ground-truth/crowdplanner"]["success_rate"] == 0.0


def test_experiment_and_summary_keys() -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    _, runs = run_experiment(
        scene,
        2,
        ("ground-truth",),
        ("astar-shortest",),
        seed=3,
        config=FAST,
        flow_map=_blank_map(scene.bounds),
    )
    assert [(r.task, r.seed) for r in runs] == [(0, 3), (0, 4)]
    s = summarize([r.record() for r in runs])["ground-truth/astar-shortest"]
    for key in ("success_rate", "ca_actions_mean", "ca_actions_std", "collisions", "success_ci"):
        assert key in s
    assert s["success_rate"] == 1.0 and s["runs"] == 2
    assert s["ca_per_100m_mean"] == pytest.approx(
        np.mean([100 * r.metrics["ca_actions"] / r.metrics["path_length"] for r in runs])
    )
    # the second detector never counts more actions than the paper's
    assert all(r.metrics["ca_sustained"] <= r.metrics["ca_actions"] for r in runs)
    assert s["ca_sustained_mean"] == pytest.approx(
        np.mean([r.metrics["ca_sustained"] for r in runs])
    )


def test_ca_actions_per_100m_leave_out_runs_that_hardly_drove() -> None:
    base = {"localizer": "amcl", "planner": "astar-social", "success": True, "reason": "goal"}
    base |= {"time": 60.0, "min_distance": 1.0, "time_intimate": 0.0, "time_personal": 0.0}
    base |= {"localization_rmse": 0.1}
    records = [
        base | {"ca_actions": ca, "path_length": length}
        for ca, length in ((10.0, 50.0), (30.0, 100.0), (5.0, 0.5))
    ]
    s = summarize(records)["amcl/astar-social"]
    assert s["stopped_off_goal"] == 0 and np.isnan(s["off_goal_distance_median"])
    assert s["ca_actions_mean"] == pytest.approx(15.0)  # every run
    assert s["ca_per_100m_mean"] == pytest.approx(25.0)  # 20 and 30; the 0.5 m run left out
    lo, hi = s["ca_per_100m_ci"]
    assert 0.0 <= lo < 25.0 < hi
    assert np.isnan(s["ca_sustained_mean"])  # records from before the second detector
    records[0]["ca_sustained"] = 4.0
    assert np.isnan(summarize(records)["amcl/astar-social"]["ca_sustained_mean"])  # not all
    for r, c in zip(records, (4.0, 6.0, 2.0), strict=True):
        r["ca_sustained"] = c
    assert summarize(records)["amcl/astar-social"]["ca_sustained_mean"] == pytest.approx(4.0)


def test_runs_stopped_off_goal_report_how_far_off_they_stopped() -> None:
    base = {"localizer": "crowd", "planner": "crowdplanner", "time": 60.0, "ca_actions": 3.0}
    base |= {"path_length": 40.0, "min_distance": 1.0, "time_intimate": 0.0}
    base |= {"time_personal": 0.0, "localization_rmse": 0.3}
    runs = [
        base | {"success": False, "reason": "stopped off goal", "goal_distance": d}
        for d in (0.6, 0.9, 1.5)
    ]
    runs.append(base | {"success": True, "reason": "goal", "goal_distance": 0.2})
    s = summarize(runs)["crowd/crowdplanner"]
    assert s["stopped_off_goal"] == 3 and s["off_goal_distance_median"] == pytest.approx(0.9)


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(0.786, abs=1e-3) and hi == pytest.approx(0.957, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0


@pytest.mark.slow
def test_plan_and_navigation_commands(tmp_path) -> None:
    scene_file = tmp_path / "empty.yaml"
    scene_file.write_text(EMPTY)
    (tmp_path / "split.yaml").write_text(SPLIT)
    map_path = tmp_path / "blank.npz"
    _blank_map((0, 0, 20, 10)).save(map_path)
    res = crowdmap(
        "plan",
        "--map",
        map_path,
        "--scene-file",
        scene_file,
        "--start",
        "2,5",
        "--goal",
        "17,5",
        "--planner",
        "astar-social",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    assert "has no cells with people on the planning grid" in res.stderr  # a blank map
    out = json.loads(res.stdout)
    assert out["found"] and out["length"] > 15
    assert out["path"][0] == [2.0, 5.0] and out["path"][-1] == [17.0, 5.0]
    res = crowdmap(
        "plan", "--map", map_path, "--scene-file", scene_file, "--start", "10,5", "--goal", "17,5"
    )
    assert res.returncode == 2 and "start: (10, 5) is blocked: inside an obstacle" in res.stderr
    assert "Traceback" not in res.stderr
    res = crowdmap(
        "experiment",
        "navigation",
        "--scene-file",
        scene_file,
        "--runs",
        "1",
        "--localizers",
        "ground-truth",
        "--planners",
        "astar-shortest,crowdplanner",
        "--mapping-duration",
        "60",
        "--out",
        tmp_path / "nav",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert set(summary) == {"ground-truth/astar-shortest", "ground-truth/crowdplanner"}
    assert summary["ground-truth/crowdplanner"]["success_rate"] == 1.0
    for name in ("trajectories.png", "success.png", "ca_actions.png", "result.json", "flowmap.npz"):
        assert (tmp_path / "nav" / name).exists()
    res = crowdmap(
        "plan",
        "--map",
        map_path,
        "--scene-file",
        scene_file.parent / "split.yaml",
        "--start",
        "2,5",
        "--goal",
        "17,5",
        "--json",
    )
    assert res.returncode == 1 and json.loads(res.stdout)["found"] is False
    res = crowdmap("experiment", "navigation", "fountain", "--planners", "dijkstra", "--out", "x")
    assert res.returncode == 2 and "--planners: expected a comma-separated list" in res.stderr


def test_intervals_match_scipy_and_the_textbook():
    from crowdmap.experiments.navigation import mean_interval

    # Wilson by hand for 45 of 50: centre (p + z²/2n) / (1 + z²/n), half-width as usual
    z, n, p = 1.959964, 50, 0.9
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert wilson_interval(45, 50) == pytest.approx((centre - half, centre + half))
    assert wilson_interval(10, 10)[1] == 1.0 and math.isnan(wilson_interval(0, 0)[0])
    lo, hi = mean_interval(np.array([1.0, 2.0, 3.0, 4.0]))
    half = 3.182446 * np.std([1, 2, 3, 4], ddof=1) / 2  # t(0.975, 3) s / sqrt(4)
    assert (lo, hi) == pytest.approx((2.5 - half, 2.5 + half))
    assert mean_interval(np.array([2.0, 2.0])) == (2.0, 2.0)


def test_stuck_settings_are_checked():
    with pytest.raises(InputError, match=r"NavigationConfig\.stuck_time: input should be greater"):
        NavigationConfig(stuck_time=0.0)
    with pytest.raises(InputError, match="stuck_distance"):
        NavigationConfig(stuck_distance=math.nan)
    with pytest.raises(InputError, match=r"lost\.max_wait: a stop to relocalize"):
        NavigationConfig(stuck_time=5.0)  # the default 10 s wait would end as stuck
    NavigationConfig(stuck_time=math.inf)  # the check off


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf - inf
def test_a_broken_covariance_ends_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    import crowdmap.experiments.navigation as nav

    real = nav.make_localizer

    def broken(*args: object, **kwargs: object) -> object:
        loc = real(*args, **kwargs)
        loc.filter.particles[:5, 0] = np.inf  # type: ignore[union-attr]
        return loc

    monkeypatch.setattr(nav, "make_localizer", broken)
    scene = parse_scene(EMPTY, "empty.yaml")
    run = run_navigation(scene, _blank_map(scene.bounds), "crowd", "astar-shortest", 0, 1, FAST)
    assert run.reason == "localizer failed"


def test_the_navigation_map_is_built_along_the_tasks() -> None:
    """The mapping route passes the task's start and goal, goes round the box rather than
    through it, and keeps its waypoints about 1 m apart; by default it drives the social
    loop (planned on a first map) and then the shortest one."""
    from crowdmap.experiments.navigation import navigation_mapping_config, navigation_route

    scene = parse_scene(EMPTY, "empty-test")
    route = np.asarray(task_route(scene))
    task = scene.robot.tasks[0]
    for point in (task.start[:2], task.goal):
        assert np.linalg.norm(route - point, axis=1).min() < 1.0
    assert np.linalg.norm(route - [10.0, 5.0], axis=1).min() > 1.5 + scene.robot.radius
    gaps = np.linalg.norm(np.diff(route, axis=0), axis=1)
    assert 0.9 < np.median(gaps) < 1.5 and gaps.max() < 2.0
    shortest_only = replace(FAST, mapping_planners=("astar-shortest",))
    assert navigation_mapping_config(scene, 1, shortest_only).route == task_route(scene, FAST)
    both = replace(FAST, mapping_duration=30.0)
    loop = task_route(scene, both)
    route = navigation_route(scene, 1, both)
    assert route[-len(loop) :] == loop
    social = np.asarray(route[: -len(loop)])
    for point in (task.start[:2], task.goal):
        assert np.linalg.norm(social - point, axis=1).min() < 1.0
    with pytest.raises(InputError, match="mapping_planners"):
        NavigationConfig(mapping_planners=("dijkstra",))
    no_tasks = parse_scene(
        EMPTY.replace("  tasks:\n    - {start: [2, 5, 0], goal: [17, 5]}\n", ""), "no-tasks"
    )
    with pytest.raises(InputError, match="no robot tasks"):
        task_route(no_tasks)


def test_ca_plot_keeps_its_bars_readable_when_an_interval_is_huge() -> None:
    """Two runs give a t interval many times the bars (a quick report's): the scale
    follows the runs, and the label says the interval is cut."""
    from crowdmap.experiments.navigation import plot_ca_actions

    def cell(mean: float, std: float, ci: tuple[float, float]) -> dict[str, object]:
        return {"ca_actions_mean": mean, "ca_actions_std": std, "ca_actions_ci": ci}

    summary = {
        "crowd/astar-shortest": cell(30.0, 6.0, (0.0, 600.0)),
        "crowd/crowdplanner": cell(20.0, 4.0, (12.0, 28.0)),
    }
    ax = plot_ca_actions({"corridor": summary}, "t").axes[0]
    low, high = ax.get_ylim()
    assert low == 0.0 and 36.0 <= high <= 60.0  # 1.5 x (30 + 6), far below 600
    assert "cut" in ax.get_ylabel()
    calm = {"crowd/crowdplanner": cell(20.0, 4.0, (12.0, 28.0))}
    assert "cut" not in plot_ca_actions({"corridor": calm}, "t").axes[0].get_ylabel()
    # in one of the paper's scenes the scale also holds the paper's mean (54.6 here)
    ax = plot_ca_actions({"fountain": summary}, "t").axes[0]
    paper = [line.get_ydata()[0] for line in ax.get_lines() if line.get_marker() == "D"]
    assert paper == [pytest.approx(54.62), pytest.approx(40.38)]  # A* shortest, CrowdPlanner
    assert ax.get_ylim()[1] > 54.62


def test_success_plot_puts_each_cell_beside_the_paper() -> None:
    """One panel per scene in the paper's order; each bar is the cell's success rate, with
    the paper's rate as a diamond and the share by estimate as a circle, at their heights."""
    from crowdmap.experiments.navigation import plot_success

    def cell(rate: float, off_goal: int) -> dict[str, object]:
        return {
            "runs": 50,
            "success_rate": rate,
            "success_ci": (rate - 0.1, min(rate + 0.1, 1.0)),
            "stopped_off_goal": off_goal,
        }

    summaries = {
        "corridor": {"ground-truth/astar-shortest": cell(1.0, 0)},
        "fountain": {"crowd/crowdplanner": cell(0.58, 17), "amcl/astar-shortest": cell(0.98, 0)},
    }
    fig = plot_success(summaries, "t")
    axes = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in axes] == ["fountain", "corridor"]
    fountain = axes[0]
    assert sorted(round(p.get_height(), 2) for p in fountain.patches) == [0.58, 0.98]

    def marks(ax: Axes, marker: str) -> list[float]:
        return sorted(
            round(float(line.get_ydata()[0]), 2)
            for line in ax.get_lines()
            if line.get_marker() == marker
        )

    assert marks(fountain, "D") == [0.92, 0.96]  # the paper's AMCL + A* and crowd + CP
    assert marks(fountain, "o") == [0.92, 0.98]  # 0.58 + 17 / 50 off goal; 0.98 + 0
    assert marks(axes[1], "D") == []  # not one of the paper's scenes


def test_ca_intervals_of_few_runs_are_clipped_at_zero() -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    record = run_navigation(
        scene, _blank_map(scene.bounds), "ground-truth", "astar-shortest", 0, 1, FAST
    ).record()
    runs = [{**record, "ca_actions": 0.0}, {**record, "ca_actions": 40.0}]
    low, high = summarize(runs)["ground-truth/astar-shortest"]["ca_actions_ci"]
    assert low == 0.0 and high > 200.0  # t(0.975, 1) = 12.7: the raw interval starts below 0


def test_a_robot_behaviour_returning_nan_ends_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """navground's social force can return a NaN velocity; the robot's pose is then not
    finite, and the run ends as "controller failed" instead of raising into the sweep."""
    import navground.core as core
    from crowdmap.sim import navground_adapter as adapter

    real = adapter.Engine.command_robot

    def failing(self: adapter.Engine, velocity_world: np.ndarray) -> None:
        real(self, velocity_world)
        if self.time >= 1.0:
            self.robot.behavior.target = core.Target.Velocity((math.nan, math.nan))
            self.robot.twist = core.Twist2((math.nan, 0.0), 0.0)

    monkeypatch.setattr(adapter.Engine, "command_robot", failing)
    scene = parse_scene(EMPTY, "empty.yaml")
    run = run_navigation(
        scene, _blank_map(scene.bounds), "ground-truth", "astar-shortest", 0, 1, FAST
    )
    assert run.reason == "controller failed" and not run.success
    assert math.isclose(run.time, 1.1)
    assert np.all(np.isfinite(run.truth))
    s = summarize([run.record()])["ground-truth/astar-shortest"]
    assert s["controller_failed"] == 1


def test_only_a_crowd_localized_robot_plans_for_localizability() -> None:
    scene = parse_scene(EMPTY, "empty.yaml")
    fm = _blank_map(scene.bounds)
    crowd = scene_costmap(scene, fm, FAST, "crowd")
    assert crowd.localizability is not None and not crowd.localizability.any()
    for name in ("amcl", "ground-truth", None):
        assert scene_costmap(scene, fm, FAST, name).localizability is None
    # nothing mapped, so every move of the crowd-localized robot pays the whole penalty
    amcl_costmap = scene_costmap(scene, fm, FAST, "amcl")
    amcl = amcl_costmap.move_costs()
    free = np.isfinite(amcl)
    paid = np.where(free, crowd.move_costs(), 0.0) - np.where(free, amcl, 0.0)
    _, length = crowd._steps()
    expected = FAST.cost.localizability_penalty * np.broadcast_to(length, amcl.shape)
    assert free.any() and np.allclose(paid[free], expected[free])
    # A* shortest plans on distance alone, whatever the localizer
    assert np.array_equal(crowd.move_costs(flow=False), amcl_costmap.move_costs(flow=False))


def test_borrow_neighbours_navigates_on_the_smoothed_map() -> None:
    from crowdmap.mapper import borrow_from_neighbours

    scene = parse_scene(EMPTY, "empty.yaml")
    fm = _blank_map(scene.bounds)
    # an eastward flow mapped in every other cell of the row the robot drives along, and
    # against it in the row above: the cells between have no modes of their own
    angle, speed = fm.mode_angle.copy(), fm.mode_speed.copy()
    weight, count = fm.mode_weight.copy(), fm.mode_count.copy()
    for row, direction in ((5, 0.0), (6, np.pi)):
        angle[row, ::2, 0], speed[row, ::2, 0] = direction, 1.0
        weight[row, ::2, 0], count[row, ::2, 0] = 1.0, 10
    cells = np.where(count[..., 0] > 0, 10, 0)
    sparse = replace(
        fm,
        mode_angle=angle,
        mode_speed=speed,
        mode_weight=weight,
        mode_count=count,
        cell_count=cells,
        coverage=np.full(cells.shape, 60.0),
        mode_kappa=None,
        mode_speed_std=None,
    )
    smoothed = borrow_from_neighbours(sparse)
    assert smoothed.n_modes.sum() > sparse.n_modes.sum()  # the option has work to do
    assert FAST.borrow_neighbours  # the default
    off = replace(FAST, borrow_neighbours=False)
    a = run_navigation(scene, sparse, "crowd", "crowdplanner", 0, 3, FAST)
    b = run_navigation(scene, smoothed, "crowd", "crowdplanner", 0, 3, off)
    c = run_navigation(scene, sparse, "crowd", "crowdplanner", 0, 3, off)
    assert np.array_equal(a.truth, b.truth) and np.array_equal(a.estimate, b.estimate)
    assert np.array_equal(a.plan, b.plan)
    # the map handed in is not changed, and without the option it is used as given
    assert np.array_equal(sparse.n_modes, np.where(cells > 0, 1, 0))
    assert not np.array_equal(c.estimate, a.estimate) or not np.array_equal(c.truth, a.truth)
