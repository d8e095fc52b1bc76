"""The gymnasium environment: the checker, determinism, the end of an episode, vectors."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from crowdmap import InputError  # noqa: E402
from crowdmap.experiments.navigation import NavigationConfig  # noqa: E402
from crowdmap.gym import ENV_ID, CrowdNavEnv, RewardWeights  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

#: A short mapping run, for the observations that need a flow map.
QUICK_MAP = NavigationConfig(mapping_duration=20.0)


def toward_path(obs: dict) -> np.ndarray:
    """A simple policy: full speed towards the second point of the path ahead."""
    target = obs["path"][1]
    return (0.7 * target / max(float(np.linalg.norm(target)), 1e-6)).astype(np.float32)


def test_passes_gymnasiums_checker_with_every_observation():
    made = gymnasium.make(
        ENV_ID,
        scene="canteen",
        lidar=True,
        path=True,
        flow=True,
        config=QUICK_MAP,
        render_mode="rgb_array",
    )
    env = made.unwrapped
    check_env(env, skip_render_check=False)
    obs, info = env.reset(seed=1, options={"task": 0})
    assert info["task"] == 0 and set(obs) == set(env.observation_space.spaces)
    assert obs["flow"].shape == (9, 9, 2) and np.any(obs["flow"] != 0)  # the map has flows
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_registered_and_the_same_seed_gives_the_same_episode():
    a, b = gymnasium.make(ENV_ID, scene="fountain"), gymnasium.make(ENV_ID, scene="fountain")
    first, _ = a.reset(seed=7)
    again, _ = b.reset(seed=7)
    other, _ = b.reset(seed=8)
    assert all(np.array_equal(first[k], again[k]) for k in first)
    assert not all(np.array_equal(first[k], other[k]) for k in first)
    b.reset(seed=7)
    for k in range(30):
        action = np.array([0.5, 0.2 * np.sin(k / 5)], np.float32)
        x, y = a.step(action), b.step(action)
        assert all(np.array_equal(x[0][key], y[0][key]) for key in x[0]) and x[1:4] == y[1:4]


def test_goal_collision_and_timeout_end_the_episode_with_their_terms():
    # a goal tolerance wider than the scene: the first step reaches it
    env = CrowdNavEnv("canteen", config=NavigationConfig(goal_tolerance=1000.0))
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert terminated and not truncated and info["outcome"] == "goal"
    assert info["reward_terms"]["goal"] == RewardWeights().goal
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    # a one-second timeout: truncated, not terminated, after 10 steps of 0.1 s
    env = CrowdNavEnv("canteen", config=NavigationConfig(min_timeout=1.0, timeout_per_metre=0.01))
    env.reset(seed=0)
    steps = [env.step(np.zeros(2, np.float32)) for _ in range(10)]
    assert not any(s[2] or s[3] for s in steps[:-1])
    assert steps[-1][3] and not steps[-1][2] and steps[-1][4]["outcome"] == "timeout"
    # progress is rewarded: following the path to the goal pays more than standing still
    walker = CrowdNavEnv("canteen", path=True, weights=RewardWeights(step=0.0))
    obs, _ = walker.reset(seed=2, options={"task": 1})
    total = 0.0
    for _ in range(100):
        obs, reward, terminated, truncated, info = walker.step(toward_path(obs))
        total += reward
        if terminated or truncated:
            break
    assert total > 2.0  # metres gained towards the goal in 10 s


def test_a_reward_function_replaces_the_sum():
    env = CrowdNavEnv("canteen", reward=lambda terms: -1.0 + 0.0 * terms["progress"])
    env.reset(seed=0)
    assert env.step(np.array([0.3, 0.0], np.float32))[1] == -1.0


def test_runs_in_a_vector_of_environments():
    envs = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make(ENV_ID, scene="canteen") for _ in range(2)]
    )
    try:
        obs, _ = envs.reset(seed=[3, 4])
        assert obs["goal"].shape == (2, 2)
        for _ in range(5):
            obs, reward, *_ = envs.step(np.full((2, 2), 0.3, np.float32))
        assert reward.shape == (2,) and np.all(np.isfinite(reward))
        # the same as the two environments alone
        alone = CrowdNavEnv("canteen")
        single, _ = alone.reset(seed=4)
        for _ in range(5):
            single = alone.step(np.full(2, 0.3, np.float32))[0]
        np.testing.assert_array_equal(obs["goal"][1], single["goal"])
    finally:
        envs.close()


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: CrowdNavEnv(localizer="gps"), "localizer"),
        (lambda: CrowdNavEnv(max_people=0), "max_people"),
        (lambda: CrowdNavEnv(flow_size=4), "flow_size"),
        (lambda: CrowdNavEnv(render_mode="human"), "render_mode"),
        (lambda: CrowdNavEnv().reset(seed=0, options={"task": 9}), r"options\['task'\]"),
        (lambda: CrowdNavEnv().reset(seed=0, options={"start": 1}), "options"),
        (lambda: CrowdNavEnv().step(np.zeros(2)), "step"),
    ],
)
def test_bad_input(make, name: str):
    with pytest.raises(InputError, match=rf"^{name}"):
        make()


def test_a_bad_action_is_refused():
    env = CrowdNavEnv("canteen")
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"^action: expected a finite"):
        env.step(np.array([np.nan, 0.0]))


def test_a_policy_runs_as_a_navigation_run_beside_the_planners():
    from crowdmap.experiments.navigation import run_navigation, run_policy, summarize
    from crowdmap.sim.scene import load_scene

    scene = load_scene("canteen")
    config = NavigationConfig(min_timeout=8.0, timeout_per_metre=0.1)
    run = run_policy(scene, None, "ground-truth", toward_path, 1, 5, config, path=True)
    assert run.planner == "policy" and run.reason in ("timeout", "goal", "collision-pedestrian")
    assert run.truth.shape == run.estimate.shape and run.truth.shape[1] == 3
    assert run.metrics["path_length"] > 2.0 and np.isfinite(run.metrics["min_distance"])
    assert run.metrics["localization_rmse"] == 0.0  # the true pose
    # the planner's run of the same task and crowd seed starts in the same crowd
    planned = run_navigation(scene, None, "ground-truth", "astar-shortest", 1, 5, config)
    np.testing.assert_array_equal(planned.truth[0], run.truth[0])
    table = summarize([run.record(), planned.record()])
    assert set(table) == {"ground-truth/policy", "ground-truth/astar-shortest"}


def test_a_localizer_reporting_nan_ends_the_episode_and_the_observation_stays_valid():
    env = CrowdNavEnv("canteen", localizer="amcl")
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2, np.float32))
    env._loc.filter.particles[:] = np.nan  # type: ignore[union-attr]  # a broken filter
    obs, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert terminated and not truncated and info["outcome"] == "localizer failed"
    assert env.observation_space.contains(obs)


def test_a_robot_behaviour_returning_nan_ends_the_episode():
    import navground.core as core

    env = CrowdNavEnv("canteen")
    env.reset(seed=0)
    before, *_ = env.step(np.zeros(2, np.float32))
    env._episode.engine.robot.twist = core.Twist2((np.nan, 0.0), 0.0)  # as a NaN behaviour
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert terminated and not truncated and info["outcome"] == "controller failed"
    assert reward == 0.0 and all(np.all(np.isfinite(v)) for v in obs.values())
    for key in before:
        np.testing.assert_array_equal(obs[key], before[key])  # the last observation


def test_the_environment_navigates_on_the_map_smoothed_as_the_experiment_does():
    from dataclasses import replace

    from crowdmap.flowmap import FlowMap
    from crowdmap.grid import Grid
    from crowdmap.mapper import borrow_from_neighbours
    from crowdmap.sim.scene import load_scene

    grid = Grid.from_extent(load_scene("canteen").bounds, 1.0)
    shape = (*grid.shape, 1)
    angle, count = np.full(shape, np.nan), np.zeros(shape, np.int64)
    angle[5, 5, 0], count[5, 5, 0] = 0.5, 10  # one mapped cell: its neighbours borrow it
    ones = np.where(count > 0, 1.0, np.nan)
    sparse = FlowMap(grid, angle, ones, ones, count, count[..., 0])
    on = CrowdNavEnv("canteen", flow=True, flow_map=sparse, config=QUICK_MAP)
    off = CrowdNavEnv(
        "canteen", flow=True, flow_map=sparse, config=replace(QUICK_MAP, borrow_neighbours=False)
    )
    assert QUICK_MAP.borrow_neighbours  # the default
    assert on.flow_map.n_modes.sum() == 9  # the cell and its 8 neighbours
    assert np.array_equal(
        on.flow_map.mode_angle, borrow_from_neighbours(sparse).mode_angle, equal_nan=True
    )
    assert off.flow_map is sparse
