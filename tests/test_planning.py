"""Costmap layers and move cost, planners, path following and the navigation metrics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap
from crowdmap.grid import Grid
from crowdmap.metrics import ca_actions, proximity
from crowdmap.planning import (
    CarrotFollower,
    Costmap,
    CostParams,
    LiveFlow,
    make_planner,
    read_ros_map,
)
from crowdmap.planning.costmap import OFFSETS, localizability_layer
from crowdmap.planning.planners import CrowdPlanner
from crowdmap.planning.search import shortest_path

EAST, NORTH, WEST, SOUTH, NE = (
    4,
    6,
    3,
    1,
    7,
)  # directions (row, col): (0,1) (1,0) (0,-1) (-1,0) (1,1)


def _flow_map(grid: Grid, angle: np.ndarray, seen: np.ndarray | None = None) -> FlowMap:
    """One mode per cell with direction `angle` (rows, cols; NaN = no mode)."""
    a = angle[..., None].astype(float)
    present = ~np.isnan(a)
    counts = np.where(present, 10, 0).astype(np.int64)
    cell_count = counts[..., 0] if seen is None else np.where(seen, 10, 0)
    return FlowMap(
        grid,
        a,
        np.where(present, 1.0, np.nan),
        np.where(present, 1.0, np.nan),
        counts,
        cell_count,
    )


def test_move_cost_follows_algorithm_1_and_clamps() -> None:
    grid = Grid((0, 0), 1.0, (3, 3))
    cm = Costmap.build(grid, flow_map=_flow_map(grid, np.zeros((3, 3))))  # everyone heads east
    c = cm.move_costs()[1, 1]
    assert c[EAST] == pytest.approx(0.2)  # |v| - |v| = 0, clamped at c_min |v|
    assert c[WEST] == pytest.approx(2.0)  # |v| + w_rc |v|
    assert c[NORTH] == pytest.approx(1.5)  # |v| + w_lc |v|
    assert c[NE] == pytest.approx(np.sqrt(2) - 1 + 0.5)
    plain = cm.move_costs(flow=False)[1, 1]
    assert plain[EAST] == pytest.approx(1.0) and plain[NE] == pytest.approx(np.sqrt(2))


def test_unobserved_cells_pay_the_penalty_and_inf_blocks_them() -> None:
    grid = Grid((0, 0), 1.0, (1, 3))
    seen = np.array([[True, False, True]])
    fm = _flow_map(grid, np.full((1, 3), np.nan), seen=seen)
    cm = Costmap.build(grid, flow_map=fm, params=CostParams(unobserved_penalty=2.0))
    assert cm.move_costs()[0, 1, EAST] == pytest.approx(3.0)
    assert cm.move_costs()[0, 0, EAST] == pytest.approx(1.0)  # seen, standing only: distance
    cm = Costmap.build(grid, flow_map=fm, params=CostParams(unobserved_penalty=np.inf))
    assert cm.blocked.tolist() == [[False, True, False]]  # flow-only: unseen is blocked
    for name in ("astar-shortest", "astar-social", "crowdplanner"):
        assert make_planner(name, cm).plan((0.5, 0.5), (2.5, 0.5)).found is False


def test_static_layer_inflates_and_forbids_corner_cutting() -> None:
    occ_grid = Grid((0, 0), 0.1, (40, 40))
    occupied = np.zeros(occ_grid.shape, dtype=bool)
    occupied[:, 20] = True  # a wall at x = 2.05
    grid = Grid((0, 0), 0.5, (8, 8))
    cm = Costmap.build(grid, (occ_grid, occupied), inflation=0.3)
    cols_blocked = np.flatnonzero(cm.blocked.all(axis=0))
    assert cols_blocked.tolist() == [4]  # the cell centred at x = 2.25 only
    costs = cm.move_costs(flow=False)
    assert np.isinf(costs[2, 3, EAST]) and np.isinf(costs[2, 3, NE])
    assert np.isfinite(costs[2, 2, EAST])
    assert make_planner("astar-shortest", cm).plan((0.5, 0.5), (3.5, 0.5)).found is False
    # a diagonal between two free cells past the corner of a blocked one is forbidden too
    blocked = Costmap(grid, np.zeros((8, 8), bool), np.zeros((8, 8, 1, 2)), np.ones((8, 8), bool))
    blocked.blocked[3, 4] = True
    c = blocked.move_costs(flow=False)
    assert np.isinf(c[2, 4, NE])  # (2, 4) -> (3, 5) would graze the corner of (3, 4)
    assert np.isfinite(c[2, 4, EAST]) and np.isfinite(c[2, 5, NORTH])
    assert np.isfinite(c[4, 4, NE])


def test_social_planner_keeps_to_the_lane_that_flows_its_way() -> None:
    """A 40 x 6 m corridor whose southern half flows east and northern half west; start and
    goal in the northern lane, goal to the east."""
    grid = Grid((0, 0), 0.5, (12, 80))
    angle = np.where(np.arange(12)[:, None] < 6, 0.0, np.pi) * np.ones((12, 80))
    cm = Costmap.build(grid, flow_map=_flow_map(grid, angle))
    start, goal = (1.0, 4.75), (39.0, 4.75)
    shortest = make_planner("astar-shortest", cm).plan(start, goal)
    social = make_planner("astar-social", cm).plan(start, goal)
    crowd = make_planner("crowdplanner", cm).plan(start, goal)
    south = lambda p: float(np.mean(p.xy[:, 1] < 3.0))  # noqa: E731
    assert south(shortest) == 0.0
    assert south(social) > 0.8 and south(crowd) > 0.8
    assert crowd.cost == pytest.approx(social.cost)
    assert social.length > shortest.length
    # The plain-distance heuristic overestimates here: A* returns a costlier path.
    paper = Costmap.build(
        grid, flow_map=_flow_map(grid, angle), params=CostParams(heuristic="paper")
    )
    greedy = make_planner("astar-social", paper).plan(start, goal)
    assert greedy.cost > social.cost + 0.5
    with pytest.raises(InputError, match="admissible heuristic"):
        make_planner("crowdplanner", paper)


def test_crowdplanner_repairs_from_the_live_layer() -> None:
    grid = Grid((0, 0), 0.5, (12, 80))
    cm = Costmap.build(grid, flow_map=_flow_map(grid, np.zeros((12, 80))))  # all east
    planner = make_planner("crowdplanner", cm)
    first = planner.plan((1.0, 3.0), (39.0, 3.0))
    assert first.found
    # The robot now sees people coming west along its line: the repaired plan avoids it.
    xs = np.arange(3.0, 20.0, 0.25)
    # observations [x, y, l, theta]: 1 m walked in the 1 s window, heading west
    people = np.column_stack((xs, np.full_like(xs, 3.0), np.ones_like(xs), np.full_like(xs, np.pi)))
    live = LiveFlow.from_observations(grid, people)
    again = planner.update((1.0, 3.0), live)
    assert again is not None and again.found
    on_line = np.abs(again.xy[:, 1] - 3.25) < 0.3
    assert np.mean(on_line[(again.xy[:, 0] > 4) & (again.xy[:, 0] < 19)]) < 0.2
    social = make_planner("astar-social", cm)
    assert social.update((1.0, 3.0), live) is None  # the A* planners keep their path
    blended = Costmap.build(grid, flow_map=_flow_map(grid, np.zeros((12, 80))))
    assert again.cost == pytest.approx(
        shortest_path(blended.move_costs(live=live), (6, 2), (6, 78), blended.h_scale)[1]
    )
    # nothing new: the repaired path is the same, so the current one is kept
    assert planner.update((1.0, 3.0), live) is None


def test_crowdplanner_keeps_its_path_unless_a_new_one_is_cheaper_by_the_margin() -> None:
    grid = Grid((0, 0), 0.5, (12, 80))
    cm = Costmap.build(grid, flow_map=_flow_map(grid, np.zeros((12, 80))))
    xs = np.arange(3.0, 20.0, 0.25)
    against = np.column_stack(
        (xs, np.full_like(xs, 3.0), np.ones_like(xs), np.full_like(xs, np.pi))
    )
    # one person-second per cell of people walking against the flow on the line: a small
    # change; with a 90 % margin nothing is replaced, with none the repair is taken
    live = LiveFlow.from_observations(grid, against, weights=np.full(len(xs), 0.5))
    sticky = CrowdPlanner(cm, replan_margin=0.9)
    eager = CrowdPlanner(cm, replan_margin=0.0)
    for planner in (sticky, eager):
        planner.plan((1.0, 3.0), (39.0, 3.0))
    assert sticky.update((1.0, 3.0), live) is None
    taken = eager.update((1.0, 3.0), live)
    assert taken is not None and taken.found
    with pytest.raises(InputError, match="replan_margin"):
        CrowdPlanner(cm, replan_margin=1.0)
    with pytest.raises(InputError, match="plan\\(start, goal\\) first"):
        CrowdPlanner(cm).update((1.0, 3.0))


def test_live_flow_opposite_walkers_cancel_resistance_not_lubrication() -> None:
    grid = Grid((0, 0), 1.0, (3, 3))
    # a tiny prior: the live layer alone decides
    cm = Costmap.build(grid, params=CostParams(live_prior=1e-9))
    live = LiveFlow.from_observations(grid, [[1.5, 1.5, 1.0, 0.0], [1.5, 1.5, 1.0, np.pi]])
    c = cm.move_costs(live=live)[1, 1]
    assert c[EAST] == pytest.approx(1.0) and c[WEST] == pytest.approx(1.0)
    assert c[NORTH] == pytest.approx(1.5)
    # one walker heading north: going north is cheap, south dear; standing people are no flow
    live = LiveFlow.from_observations(grid, [[1.5, 1.5, 1.2, np.pi / 2], [1.5, 1.5, 0.1, 0]])
    c = cm.move_costs(live=live)[1, 1]
    assert c[NORTH] == pytest.approx(1.0 - 0.5) and c[SOUTH] == pytest.approx(1.0 + 0.5)
    assert live.weight[1, 1] == pytest.approx(2.0)


def test_live_layer_blends_with_the_map_by_person_seconds() -> None:
    grid = Grid((0, 0), 1.0, (3, 3))
    cm = Costmap.build(grid, flow_map=_flow_map(grid, np.zeros((3, 3))))  # mapped: all east
    mapped = cm.move_costs()[1, 1, EAST]
    assert mapped == pytest.approx(0.2)  # with the flow: clamped at c_min
    west = [[1.5, 1.5, 1.0, np.pi]]
    costs = []
    for seconds in (0.5, 5.0, 50.0):
        live = LiveFlow.from_observations(grid, west, weights=[seconds])
        costs.append(cm.move_costs(live=live)[1, 1, EAST])
    # beta = n / (n + 5): against the flow costs 1 + (beta - (1 - beta)) once beta > 0.4
    beta = np.array([0.5, 5.0, 50.0]) / (np.array([0.5, 5.0, 50.0]) + 5.0)
    assert costs == pytest.approx(np.maximum(1.0 + 2 * beta - 1.0, 0.2))
    assert costs[0] < costs[1] < costs[2] < 2.0


def test_live_layer_replaces_the_mapped_costs_of_the_cells_it_covers_only() -> None:
    rng = np.random.default_rng(3)
    grid = Grid((0, 0), 0.5, (12, 16))
    blocked = rng.random((12, 16)) < 0.1
    cm = Costmap(grid, blocked, rng.normal(size=(12, 16, 2, 2)) * 0.4, rng.random((12, 16)) < 0.8)
    before = cm.move_costs()
    live = LiveFlow.from_observations(
        grid, rng.uniform([0, 0, 0.5, -4], [8, 6, 1.5, 4], (30, 4)), weights=np.full(30, 1e9)
    )
    with_live, seen = cm.move_costs(live=live), live.seen
    assert np.array_equal(with_live[~seen], before[~seen])
    steps = OFFSETS[:, ::-1] * 0.5
    length = np.linalg.norm(steps, axis=1)
    rc = -(live.mean_direction[seen] @ steps.T)
    expect = np.maximum(length + rc + 0.5 * live.mean_abs_sin[seen] * length, 0.2 * length)
    free = np.isfinite(before[seen])  # blocked moves stay blocked
    assert np.array_equal(np.isinf(with_live), np.isinf(before))
    # overwhelming live weight: the live layer's costs (the map's share is 1e-8)
    assert np.allclose(with_live[seen][free], expect[free], atol=1e-6)
    assert np.array_equal(cm.move_costs(), before)  # the costmap itself never changed
    with pytest.raises(dataclasses.FrozenInstanceError):
        cm.blocked = np.ones_like(blocked)  # type: ignore[misc]


@pytest.mark.parametrize("name", ["astar-shortest", "astar-social", "crowdplanner"])
def test_paths_run_from_the_start_point_to_the_goal_point(name: str) -> None:
    # Start and goal off their cells' centres: a path through centres only would stop
    # 0.35 m from a goal on a cell corner, most of the 0.5 m success radius.
    grid = Grid((0, 0), 0.5, (12, 80))
    cm = Costmap.build(grid, flow_map=_flow_map(grid, np.zeros((12, 80))))
    planner = make_planner(name, cm)
    plan = planner.plan((1.1, 3.0), (39.0, 3.0))
    assert plan.found
    np.testing.assert_array_equal(plan.xy[0], [1.1, 3.0])
    np.testing.assert_array_equal(plan.xy[-1], [39.0, 3.0])
    np.testing.assert_allclose(plan.xy[1:-1], cm.center(plan.cells[1:-1]))
    assert plan.length == pytest.approx(np.linalg.norm(np.diff(plan.xy, axis=0), axis=1).sum())
    if name == "crowdplanner":  # a repair starts at the robot and still ends on the goal
        xs = np.arange(3.0, 20.0, 0.25)
        west = np.column_stack(
            (xs, np.full_like(xs, 3.0), np.ones_like(xs), np.full_like(xs, np.pi))
        )
        again = planner.update((2.3, 2.9), LiveFlow.from_observations(grid, west))
        assert again is not None and again.found
        np.testing.assert_array_equal(again.xy[0], [2.3, 2.9])
        np.testing.assert_array_equal(again.xy[-1], [39.0, 3.0])
    one_cell = planner.plan((1.1, 3.0), (1.2, 3.1))
    np.testing.assert_array_equal(one_cell.xy, [[1.2, 3.1]])


def test_bad_start_and_goal() -> None:
    occ_grid = Grid((0, 0), 0.1, (50, 50))
    occupied = np.zeros(occ_grid.shape, dtype=bool)
    occupied[20:30, 20:30] = True
    cm = Costmap.build(Grid((0, 0), 0.5, (10, 10)), (occ_grid, occupied))
    planner = make_planner("astar-shortest", cm)
    with pytest.raises(InputError, match=r"start: \(9, 1\) is outside the map's extent"):
        planner.plan((9, 1), (1, 1))
    with pytest.raises(InputError, match=r"goal: .*is blocked: inside an obstacle.*--snap"):
        planner.plan((1, 1), (2.5, 2.5))
    snapped = make_planner("astar-shortest", cm, snap=True).plan((1, 1), (2.5, 2.5))
    assert snapped.found and snapped.snapped and "goal snapped" in snapped.snapped[0]
    assert not cm.blocked[tuple(snapped.cells[-1])]
    lost = make_planner("astar-shortest", cm, snap=True).plan((9, 1), (1, 1))  # off the map
    assert lost.found and "off the map" in lost.snapped[0]
    assert tuple(lost.cells[0]) == (2, 9) and lost.xy[0, 0] < 5.0  # on the map's edge
    edge = occupied.copy()
    edge[0:10, 20:30] = True  # a block on the map's edge, y 0-1 m, x 2-3 m
    cm_edge = Costmap.build(Grid((0, 0), 0.5, (10, 10)), (occ_grid, edge))
    off = make_planner("astar-shortest", cm_edge, snap=True).plan((2.5, -2.0), (1, 4))
    assert off.found and off.snapped[0].startswith("start (2.5, -2) is off the map")
    assert off.snapped[1].startswith("start snapped from (2.5, -2) to")  # the point given
    with pytest.raises(InputError, match="planner: expected one of"):
        make_planner("rrt", cm)
    with pytest.raises(InputError, match="c_min"):
        CostParams(c_min=0)
    with pytest.raises(InputError, match=r"inflation: expected at least half the 0\.5 m cell"):
        Costmap.build(Grid((0, 0), 0.5, (10, 10)), (occ_grid, occupied), inflation=0.1)


def test_ros_map_round_trip(tmp_path) -> None:
    grid = Grid((-2.0, 1.0), 0.5, (4, 6))
    counts = np.zeros((4, 6), dtype=np.int64)
    counts[0, :3] = 5
    fm = FlowMap(
        grid,
        np.full((4, 6, 1), np.nan),
        np.full((4, 6, 1), np.nan),
        np.full((4, 6, 1), np.nan),
        np.zeros((4, 6, 1), dtype=np.int64),
        counts,
    )
    _, yaml_path = fm.to_ros_map(tmp_path / "m.pgm")
    read_grid, occupied = read_ros_map(yaml_path)
    assert read_grid == grid
    assert (occupied == (counts == 0)).all()  # unknown counts as occupied
    _, occupied = read_ros_map(yaml_path, unknown_occupied=False)
    assert not occupied.any()
    (tmp_path / "bad.yaml").write_text("image: m.pgm\nresolution: 0.5\n")
    with pytest.raises(InputError, match=r"bad.yaml: missing field 'origin'"):
        read_ros_map(tmp_path / "bad.yaml")
    with pytest.raises(InputError, match=r"none.yaml: cannot read it"):
        read_ros_map(tmp_path / "none.yaml")


def test_costmap_default_inflation_fits_a_coarse_grid() -> None:
    """The default blocking radius is 0.3 m, or half the cell where that is more, so a
    static layer on the mapper's default 1 m grid needs no inflation argument."""
    grid = Grid((0.0, 0.0), 1.0, (4, 6))
    occupied = np.zeros(grid.shape, dtype=bool)
    occupied[:, 3] = True  # a wall one cell thick
    cm = Costmap.build(grid, (grid, occupied))
    assert cm.blocked[:, 3].all() and not cm.blocked[:, :3].any()
    with pytest.raises(InputError, match=r"^inflation: expected at least half"):
        Costmap.build(grid, (grid, occupied), inflation=0.3)


def test_planners_take_a_pose_and_refuse_other_shapes() -> None:
    """A localizer's estimate (x, y, theta) plans as its (x, y); anything else is refused
    with one line naming the argument."""
    cm = Costmap.build(Grid((0.0, 0.0), 0.5, (10, 10)))
    for name in ("astar-shortest", "crowdplanner"):
        planner = make_planner(name, cm)
        a = planner.plan((0.5, 0.5, 1.0), (4.0, 4.0))
        b = make_planner(name, cm).plan((0.5, 0.5), (4.0, 4.0))
        np.testing.assert_array_equal(a.xy, b.xy)
        for bad in ((1.0,), (1.0, 2.0, 3.0, 4.0), (np.nan, 1.0)):
            with pytest.raises(InputError, match=r"^start: expected a finite point"):
                planner.plan(bad, (4.0, 4.0))
    planner = make_planner("crowdplanner", cm)
    planner.plan((0.5, 0.5), (4.0, 4.0))
    with pytest.raises(InputError, match=r"^pose: expected a finite point"):
        planner.update((1.0,))


def test_carrot_follower() -> None:
    path = np.column_stack((np.linspace(0, 10, 21), np.zeros(21)))
    f = CarrotFollower(path, max_speed=0.5, lookahead=1.0)
    assert f.command((0, 0, 0)) == pytest.approx([0.5, 0.0])
    # facing north, the carrot is to the robot's right
    v = f.command((0.0, 0.0, np.pi / 2))
    assert v[0] == pytest.approx(0, abs=1e-9) and v[1] == pytest.approx(-0.5)
    # progress never goes back; near the goal it slows down
    f.command((8.0, 0.0, 0.0))
    assert f.command((2.0, 0.0, 0.0))[0] > 0  # still heads to the carrot ahead of 8 m
    assert np.linalg.norm(f.command((9.8, 0.0, 0.0))) == pytest.approx(0.5 * 0.2)


def test_ca_actions_on_hand_made_profiles() -> None:
    dt = 0.1
    steady = np.tile([0.5, 0.0], (100, 1))
    assert ca_actions(steady, dt) == 0
    # one brake from 0.5 to 0 m/s in a step: an action lasting w steps, counted once
    brake = steady.copy()
    brake[50:] = 0.0
    assert ca_actions(brake, dt) == 1
    # two brakes separated by a steady stretch: two actions
    twice = brake.copy()
    twice[70:] = 0.5
    assert ca_actions(twice, dt) == 2
    # a gentle ramp at 0.1 m/s² stays under the 0.15 m/s² threshold
    ramp = np.column_stack((np.linspace(0, 1.0, 101), np.zeros(101)))
    assert ca_actions(ramp, dt) == 0
    # turning at constant speed is an action too: 90 degrees in a step
    turn = steady.copy()
    turn[50:] = [0.0, 0.5]
    assert ca_actions(turn, dt) == 1
    assert ca_actions(steady[:3], dt) == 0


def test_ca_actions_with_hysteresis_and_a_minimum_duration() -> None:
    dt = 0.1
    rng = np.random.default_rng(0)
    v = np.cumsum(rng.normal(0, 0.02, (400, 2)), axis=0)
    # by default, the paper's count: the runs of steps above the threshold
    above = np.linalg.norm(v[5:] - v[:-5], axis=1) / 0.5 > 0.15
    runs = int(above[0]) + int(np.count_nonzero(above[1:] & ~above[:-1]))
    assert ca_actions(v, dt) == ca_actions(v, dt, release=0.15, min_duration=0.0) == runs > 5
    # acceleration flickering about the threshold: 0.2 and 0.12 m/s², alternating
    w = 5  # steps of the 0.5 s window
    accel = np.where(np.arange(60) % 2 == 0, 0.2, 0.12)
    speed = np.concatenate((np.zeros(w), np.zeros(60)))
    for t in range(60):
        speed[w + t] = speed[t] + accel[t] * w * dt
    flicker = np.column_stack((np.concatenate((speed, np.full(20, speed[-1]))), np.zeros(85)))
    paper = ca_actions(flicker, dt)
    assert paper >= 20  # every step back above 0.15 m/s² is a new action
    assert ca_actions(flicker, dt, release=0.1) == 1  # one sustained manoeuvre
    # a one-step blip is w steps above the threshold: 0.5 s
    blip = np.tile([0.5, 0.0], (100, 1))
    blip[50:] = 0.0
    assert ca_actions(blip, dt, min_duration=0.5) == 1
    assert ca_actions(blip, dt, min_duration=0.6) == 0
    with pytest.raises(InputError, match=r"^release, min_duration"):
        ca_actions(blip, dt, release=0.2)
    with pytest.raises(InputError, match=r"^release, min_duration"):
        ca_actions(blip, dt, min_duration=-1.0)


def test_proximity() -> None:
    robot = np.array([[0.0, 0.0], [1.0, 0.0]])
    people = [np.array([[0.3, 0.0]]), np.zeros((0, 2))]
    got = proximity(robot, people, dt=0.1)
    assert got == {"min_distance": 0.3, "time_intimate": 0.1, "time_personal": 0.1}


def test_crowdplanner_update_after_a_plan_that_was_not_found():
    grid = Grid((0, 0), 1.0, (5, 5))
    cm = Costmap.build(grid)
    walled = dataclasses.replace(cm, blocked=np.zeros((5, 5), dtype=bool))
    walled.blocked[:, 2] = True
    planner = CrowdPlanner(walled)
    assert not planner.plan((0.5, 0.5), (4.5, 4.5)).found
    again = planner.update((3.5, 0.5))  # now on the goal's side of the wall
    assert again is not None and again.found


def test_localizability_layer_sums_mapped_movements_per_second_in_range() -> None:
    grid = Grid((0, 0), 1.0, (1, 9))
    angle = np.full((1, 9), np.nan)
    angle[0, 4] = 0.0  # one cell with a mode: 10 movements in 5 s watched, 2 per second
    angle[0, 8] = 0.0  # one with a mode but never watched: adds nothing
    fm = dataclasses.replace(_flow_map(grid, angle), coverage=np.array([[5.0] * 8 + [0.0]]))
    fm = dataclasses.replace(fm, cell_count=np.where(np.arange(9) == 0, 10, fm.cell_count))
    layer = localizability_layer(fm, 2.0)  # cell 0: seen, no modes, adds nothing either
    assert layer.tolist() == [[0, 0, 2, 2, 2, 2, 2, 0, 0]]


def test_localizability_penalty_charges_cells_with_little_to_match() -> None:
    grid = Grid((0, 0), 1.0, (1, 9))
    angle = np.full((1, 9), np.nan)
    angle[0, 4] = 0.0
    fm = dataclasses.replace(_flow_map(grid, angle), coverage=np.full((1, 9), 10.0))
    params = CostParams(localizability_penalty=2.0, localizability_rate=2.0)
    cm = Costmap.build(grid, flow_map=fm, params=params, sensing_range=2.0)
    assert cm.localizability is not None
    assert cm.localizability[0].tolist() == [0, 0, 1, 1, 1, 1, 1, 0, 0]  # 1 movement/s
    cost = cm.move_costs()[0, :, EAST]
    # in range: seen? no (1 + 1 unobserved) + 2 x (1 - 1/2); the mode's cell flows east
    assert cost[2] == pytest.approx(2.0 + 1.0)
    assert cost[4] == pytest.approx(0.2 + 1.0)
    assert cost[0] == pytest.approx(2.0 + 2.0)  # out of range: the whole penalty
    # no layer (not built, or no penalty): the costs of a costmap without it
    off = CostParams(localizability_penalty=0.0)
    plain = Costmap.build(grid, flow_map=fm, params=off).move_costs()[0, :, EAST]
    assert Costmap.build(grid, flow_map=fm, params=params).localizability is None
    assert Costmap.build(grid, flow_map=fm, params=params).move_costs()[0, :, EAST].tolist() == (
        plain.tolist()
    )
    free = Costmap.build(grid, flow_map=fm, params=off, sensing_range=2.0)
    assert free.move_costs()[0, :, EAST].tolist() == plain.tolist()
    # the live layer keeps the penalty: it is about the map the localizer matches
    live = LiveFlow.from_observations(grid, np.array([[0.5, 0.5, 1.0, 0.0]]))
    assert cm.move_costs(live=live)[0, 0, EAST] > cm.move_costs(live=live)[0, 4, EAST] + 2.0
    # the shortest-path planner's costs ignore it
    assert cm.move_costs(flow=False)[0, :, EAST].tolist() == [1.0] * 8 + [np.inf]
