"""Crowd route logic without physics: waypoints, passing, respawn at sinks, stuck walkers."""

from __future__ import annotations

import numpy as np
import pytest
from crowdmap import InputError
from crowdmap.sim.crowd import REACH, STUCK_AFTER, Crowd
from crowdmap.sim.scene import parse_scene

SCENE = """
name: crowd-test
bounds: [0, 0, 30, 10]
pedestrians:
  - name: loop
    count: 1
    route: {loop: [[5, 5], [25, 5]], width: 0}
  - name: flow
    count: 1
    route:
      sources: [{center: [2, 8], size: [1, 1]}]
      sinks: [{center: [28, 8], size: [1, 1]}]
      width: 0
robot:
  starts: [[15, 2, 0]]
"""


@pytest.fixture
def crowd() -> Crowd:
    c = Crowd(parse_scene(SCENE, "crowd.yaml"), np.random.default_rng(0))
    c.initial_positions()
    return c


def still(n: int = 2) -> np.ndarray:
    return np.zeros((n, 2))


def moving(n: int = 2) -> np.ndarray:
    return np.ones((n, 2))


def test_reaching_or_passing_a_waypoint_moves_on(crowd):
    target = crowd.current_targets()[0]
    other = np.array([25.0, 5.0]) if np.allclose(target, [5, 5]) else np.array([5.0, 5.0])
    pos = crowd.current_targets()
    pos[0] = target + np.array([0.0, REACH / 2])  # near it
    pos[1] = [15.0, 8.0]
    targets, respawned, _ = crowd.targets(pos, moving(), 0.1)
    np.testing.assert_allclose(targets[0], other)
    assert respawned.size == 0
    # Pushed past the next waypoint without coming near it: moves on all the same.
    beyond = other + (other - target) / np.linalg.norm(other - target) * 0.5 + np.array([0, 3])
    pos[0] = beyond
    targets, _, _ = crowd.targets(pos, moving(), 0.1)
    np.testing.assert_allclose(targets[0], target)


def test_flow_walkers_reappear_at_a_source(crowd):
    pos = crowd.current_targets()
    pos[0] = [15.0, 2.0]
    pos[1] = crowd.current_targets()[1]  # at its sink
    _, respawned, spots = crowd.targets(pos, moving(), 0.1)
    assert respawned.tolist() == [1]
    assert abs(spots[0][0] - 2) <= 0.5 and abs(spots[0][1] - 8) <= 0.5
    assert crowd.n_respawns == 1 and crowd.n_replaced == 0


def test_newcomers_are_placed_clear_of_the_robot() -> None:
    # The robot stands in a corner of the 1 x 1 m source: a quarter of the source is
    # within 0.55 m of it, so 20 arrivals placed without regard to it land there.
    robot = np.array([1.5, 7.5])
    near = {}
    for keep_clear in (None, robot):
        c = Crowd(parse_scene(SCENE, "crowd.yaml"), np.random.default_rng(0))
        c.initial_positions()
        gaps = []
        for _ in range(20):
            pos = c.current_targets()
            pos[0] = [15.0, 2.0]
            pos[1] = c.current_targets()[1]  # at its sink: a newcomer at the source
            _, respawned, spots = c.targets(pos, moving(), 0.1, keep_clear=keep_clear)
            assert respawned.tolist() == [1]
            gaps.append(np.linalg.norm(spots[0] - robot))
        near[keep_clear is not None] = min(gaps)
    assert near[False] < 0.5 < near[True]  # a walker's 2 radii (0.5 m) + 0.05 m clear


def test_stuck_walkers_are_replaced(crowd):
    pos = np.array([[15.0, 5.0], [15.0, 8.0]])
    steps = round(STUCK_AFTER / 0.1)
    for _ in range(steps - 1):
        _, respawned, _ = crowd.targets(pos, still(), 0.1)
        assert respawned.size == 0
    _, respawned, spots = crowd.targets(pos, still(), 0.1)
    assert sorted(respawned.tolist()) == [0, 1]
    assert crowd.n_replaced == 2 and crowd.n_respawns == 0
    loop_spot = spots[respawned.tolist().index(0)]
    assert 5 - 1e-9 <= loop_spot[0] <= 25 + 1e-9 and loop_spot[1] == pytest.approx(5.0)


def test_bad_shapes(crowd):
    with pytest.raises(InputError, match="positions"):
        crowd.targets(np.zeros((3, 2)), np.zeros((3, 2)), 0.1)
