"""Localization: motion model, flow-matching weights, particle filter, replay on real data."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from crowdmap import CrowdMapper, FlowMap, Grid, InputError, observations_from_tracks
from crowdmap.datasets import read_tracks
from crowdmap.experiments.replay import ReplayConfig, replay_localize
from crowdmap.geometry import angle_difference, world_to_robot, wrap_angle
from crowdmap.localization.flow_model import FlowMatchingModel, expected_q_hat
from crowdmap.localization.motion import compose, decompose, sample_motion
from crowdmap.localization.particle_filter import ParticleFilter, free_cell_sampler
from crowdmap.sim.episode import EpisodeConfig, SensorConfig
from crowdmap.sim.sensors import OdometryNoise

NAN = np.nan

#: An uncalibrated robot's odometry: every error std ten times the calibrated default's.
UNCALIBRATED = OdometryNoise().scaled(10.0)


def one_cell_map(angles: list[float]) -> FlowMap:
    """A 1 x 1 grid at the origin whose cell has the given directions."""
    k = 4
    angle = np.full((1, 1, k), NAN)
    angle[0, 0, : len(angles)] = angles
    present = ~np.isnan(angle)
    weight = np.where(present, 1.0 / max(len(angles), 1), NAN)
    return FlowMap(
        Grid((0, 0), 1.0, (1, 1)),
        angle,
        np.where(present, 1.0, NAN),
        weight,
        present.astype(np.int64),
        np.array([[len(angles)]]),
    )


# ---------------------------------------------------------------- flow model


def test_expected_q_hat_by_hand_and_by_sampling():
    got = expected_q_hat(np.array([[0.0, NAN, NAN], [0.0, np.pi, NAN], [NAN, NAN, NAN]]))
    np.testing.assert_allclose(got[:2], [0.5, 0.75])
    assert np.isnan(got[2])
    directions = np.array([0.3, 1.0, -2.0])
    theta = np.random.default_rng(0).uniform(-np.pi, np.pi, 200_000)
    q_hat = 1 - angle_difference(theta[:, None], directions).min(axis=1) / np.pi
    assert expected_q_hat(directions[None])[0] == pytest.approx(q_hat.mean(), abs=0.003)


def test_flow_weights_on_a_hand_made_cell():
    model = FlowMatchingModel(one_cell_map([0.0]), score="calibrated", floor=0.2)
    obs = np.array([[0.0, 0.0, 1.0, 0.0]])  # a movement straight ahead, from the robot's spot
    poses = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, np.pi / 2], [5.0, 5.0, 0.0]])
    ll = model.log_likelihood(poses, obs)
    # East in a one-direction east cell: q_hat 1, calibrated 1 / 0.5 = 2, p = 0.2 + 0.8 * 2.
    assert ll[0] == pytest.approx(np.log(1.8))
    # Rotated a quarter turn the movement points north: q_hat 0.5, s = 1, p = 1.
    assert ll[1] == pytest.approx(0.0, abs=1e-12)
    # Off the map: empty score 0, p = floor.
    assert ll[2] == pytest.approx(np.log(0.2))
    # The paper's literal score in a two-direction cell: q = q_hat / 1.5.
    paper = FlowMatchingModel(one_cell_map([0.0, np.pi]), score="paper", floor=0.0)
    assert paper.log_likelihood(poses[:1], obs)[0] == pytest.approx(np.log(1 / 1.5))
    calibrated = FlowMatchingModel(one_cell_map([0.0, np.pi]), score="calibrated", floor=0.0)
    assert calibrated.log_likelihood(poses[:1], obs)[0] == pytest.approx(np.log(1 / 0.75))
    assert model.log_likelihood(poses, np.empty((0, 4))).tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("score", ["calibrated", "paper"])
def test_direction_kernel_equals_the_numpy_formula_across_cells(score: str):
    """The Rust kernel of the calibrated and paper scores against the module docstring's
    formula in numpy (through `crowdmap.metrics.direction_match`, another code path), on
    a random 12 x 9 map of 0.5 m cells with 0 to 4 directions each and random poses, on
    and off the map."""
    from crowdmap.localization.flow_model import _LOG_TINY
    from crowdmap.metrics import direction_match

    rng = np.random.default_rng(7)
    rows, cols, k = 9, 12, 4
    n = rng.integers(0, k + 1, (rows, cols))
    angle = np.where(
        np.arange(k) < n[..., None], rng.uniform(-np.pi, np.pi, (rows, cols, k)), np.nan
    )
    has = ~np.isnan(angle)
    fm = FlowMap(
        Grid((-1.0, 2.0), 0.5, (rows, cols)),
        angle,
        np.where(has, 1.0, np.nan),
        np.where(has, 1.0 / np.maximum(n, 1)[..., None], np.nan),
        has.astype(np.int64) * 5,
        n * 5,
    )
    model = FlowMatchingModel(fm, score=score, floor=0.15, empty=0.1)
    poses = np.column_stack(
        (rng.uniform(-3, 7, 400), rng.uniform(0, 9, 400), rng.uniform(-np.pi, np.pi, 400))
    )
    obs = np.column_stack(
        (rng.normal(0, 2, (25, 2)), rng.uniform(0, 2, 25), rng.uniform(-np.pi, np.pi, 25))
    )
    got = model.log_likelihood(poses, obs)
    # the reference: each observation placed by each pose, scored against its cell
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0:1] + c * obs[None, :, 0] - s * obs[None, :, 1]
    y = poses[:, 1:2] + s * obs[None, :, 0] + c * obs[None, :, 1]
    phi = (obs[None, :, 3] + poses[:, 2:3]).ravel()
    r, cc, inside = fm.grid.cell_of(np.column_stack((x.ravel(), y.ravel())))
    directions = np.where(inside[:, None], angle[r, cc], np.nan)
    q_hat, q, m = direction_match(np.angle(np.exp(1j * phi)), directions, gamma=0.5)
    if score == "paper":
        value = q
    else:
        norm = expected_q_hat(angle)[r, cc]
        value = np.where(m > 0, q_hat / np.where(m > 0, norm, 1.0), 0.0)
    value = np.where(m > 0, value, 0.1)  # empty cells and off the map: `empty`
    like = np.maximum(0.15 + 0.85 * value, np.exp(_LOG_TINY))
    expected = np.log(like).reshape(x.shape).sum(axis=1)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
    assert np.any(~inside) and np.any(m == 0) and np.any(m == k)  # every case was scored


def test_flow_model_arguments():
    fm = one_cell_map([0.0])
    for kwargs, name in [
        ({"score": "lidar"}, "score"),
        ({"floor": 1.0}, "floor"),
        ({"gamma": -1.0}, "gamma"),
        ({"empty": -0.1}, "empty"),
    ]:
        with pytest.raises(InputError, match=name):
            FlowMatchingModel(fm, **kwargs)


# ---------------------------------------------------------------- motion model


def test_decompose_compose_round_trip():
    rng = np.random.default_rng(1)
    a = np.column_stack((rng.uniform(-5, 5, (50, 2)), rng.uniform(-np.pi, np.pi, 50)))
    b = np.column_stack((rng.uniform(-5, 5, (50, 2)), rng.uniform(-np.pi, np.pi, 50)))
    back = compose(a, *decompose(a, b))
    np.testing.assert_allclose(back[:, :2], b[:, :2], atol=1e-12)
    np.testing.assert_allclose(angle_difference(back[:, 2], b[:, 2]), 0.0, atol=1e-12)


def test_motion_model_mean_and_spread_match_the_noise():
    rng = np.random.default_rng(2)
    start = np.zeros((40_000, 3))
    moved = sample_motion(start, [0, 0, 0], [1.0, 0, 0], (0.0, 0.0, 0.04, 0.0), rng)
    assert moved[:, 0].mean() == pytest.approx(1.0, abs=0.005)
    assert moved[:, 0].std() == pytest.approx(0.2, rel=0.03)  # sqrt(alpha3) * 1 m
    assert np.abs(moved[:, 1]).max() < 1e-12  # no rotation noise was configured
    turned = sample_motion(start, [0, 0, 0], [0, 0, 1.0], (0.09, 0.0, 0.0, 0.0), rng)
    assert turned[:, 2].std() == pytest.approx(0.3, rel=0.03)  # sqrt(alpha1) * 1 rad
    with pytest.raises(InputError, match="alpha"):
        sample_motion(start, [0, 0, 0], [1, 0, 0], (-0.1, 0, 0, 0), rng)


# ---------------------------------------------------------------- particle filter

FIELD = 20


FIELD_ANGLE = wrap_angle(np.random.default_rng(42).uniform(-np.pi, np.pi, (FIELD, FIELD)))


def field_map() -> FlowMap:
    """A 20 x 20 m map with one random (fixed) direction per cell: no two places alike."""
    grid = Grid((0, 0), 1.0, (FIELD, FIELD))
    angle = np.full((FIELD, FIELD, 4), NAN)
    angle[..., 0] = FIELD_ANGLE
    present = ~np.isnan(angle)
    ones = np.where(present, 1.0, NAN)
    return FlowMap(grid, angle, ones, ones, present.astype(np.int64), np.full((FIELD, FIELD), 10))


def crowd_around(pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """About 20 people near the robot walking along the field, in the robot frame."""
    pts = pose[:2] + rng.uniform(-4, 4, (25, 2))
    pts = pts[np.all((pts >= 0) & (pts < FIELD), axis=1)]
    cell = np.floor(pts).astype(int)
    theta = wrap_angle(FIELD_ANGLE[cell[:, 1], cell[:, 0]] + rng.normal(0, 0.2, len(pts)))
    rel = world_to_robot(pts, pose)
    return np.column_stack((rel, np.ones(len(pts)), wrap_angle(theta - pose[2])))


def uniform_pose(n: int, rng: np.random.Generator) -> np.ndarray:
    return np.column_stack(
        (rng.uniform(0, FIELD, n), rng.uniform(0, FIELD, n), rng.uniform(-np.pi, np.pi, n))
    )


def drive(
    pf: ParticleFilter, steps: int, kidnap_at: int | None = None, injected: list | None = None
) -> list[float]:
    """Position errors (m) after each 0.2 m step, with a measurement update at each;
    `injected` gets the count of random particles injected so far, after each update."""
    pf.update_min_d = 0.19  # below the step, whatever its rounding
    model, rng = FlowMatchingModel(field_map()), np.random.default_rng(3)
    pose, odom, errors = np.array([4.0, 4.0, 0.3]), np.array([4.0, 4.0, 0.3]), []
    for k in range(steps):
        # 0.2 m straight ahead: in the odometry's frame and in the world's; a kidnapping
        # moves the robot, not the odometry, which goes on measuring straight ahead
        odom_step = np.array([0.2 * np.cos(odom[2]), 0.2 * np.sin(odom[2]), 0.0])
        pf.predict(odom, odom + odom_step)
        odom = odom + odom_step
        step = np.array([0.2 * np.cos(pose[2]), 0.2 * np.sin(pose[2]), 0.0])
        pose = np.array([14.0, 12.0, -2.0]) if k == kidnap_at else pose + step
        obs = crowd_around(pose, rng)
        if pf.wants_update:
            pf.update(FlowMatchingModel.log_likelihood(model, pf.particles, obs), len(obs))
        errors.append(float(np.hypot(*(pf.estimate().pose[:2] - pose[:2]))))
        if injected is not None:
            injected.append(pf.n_injected)
    return errors


def recovering(seed: int) -> ParticleFilter:
    return ParticleFilter(
        1000,
        alpha=(0.05,) * 4,
        recovery_alpha_slow=0.01,
        recovery_alpha_fast=0.2,
        random_pose=uniform_pose,
        seed=seed,
    )


def test_converges_from_a_wrong_initial_pose():
    pf = ParticleFilter(1000, alpha=(0.05,) * 4, seed=1)
    pf.initialize([6.0, 2.5, 0.5], std=(1.5, 1.5, 0.2))  # 2.5 m from the truth
    errors = drive(pf, 20)
    # Measured: 0.16 m after the first update, 0.11 m after eight.
    assert max(errors[2:]) < 0.3


def test_global_localization_over_the_free_cells():
    free = np.ones((FIELD, FIELD), dtype=bool)
    free[:, 15:] = False  # nobody ever walked there: no particle is drawn there
    sampler = free_cell_sampler(Grid((0, 0), 1.0, (FIELD, FIELD)), free)
    drawn = sampler(10_000, np.random.default_rng(0))
    assert drawn[:, 0].max() < 15.0 and drawn[:, 0].min() >= 0.0 and drawn[:, 1].max() < FIELD
    for seed in (1, 2, 3):
        pf = ParticleFilter(5000, alpha=(0.05,) * 4, random_pose=sampler, seed=seed)
        pf.initialize_global()
        # Measured: 0.03 to 0.05 m after 30 updates.
        assert drive(pf, 30)[-1] < 0.3
    with pytest.raises(InputError, match="free: expected shape"):
        free_cell_sampler(Grid((0, 0), 1.0, (FIELD, FIELD)), free[:3])


def test_kidnapped_robot_is_found_again_and_kept_only_with_recovery():
    # A property, not a count: given time (125 updates after the kidnapping at update
    # 35), the recovering filter finds the robot and keeps it on every seed, and the
    # plain filter never does.
    for seed in range(1, 9):
        pf = recovering(seed)
        pf.initialize([4.0, 4.0, 0.3], std=(0.3, 0.3, 0.1))
        injected: list[int] = []
        errors = drive(pf, 160, kidnap_at=35, injected=injected)
        assert errors[34] < 0.3 and errors[35] > 5.0 and pf.n_injected > 0
        # found, and no longer injecting: it stays found
        assert max(errors[140:]) < 0.5, seed
        assert injected[145] == injected[-1], seed
        plain = ParticleFilter(1000, alpha=(0.05,) * 4, seed=seed)
        plain.initialize([4.0, 4.0, 0.3], std=(0.3, 0.3, 0.1))
        assert min(drive(plain, 70, kidnap_at=35)[36:]) > 2.0  # never finds it


def test_degenerate_likelihoods_never_give_nan():
    pf = ParticleFilter(100, seed=0)
    pf.initialize([0.0, 0.0, 0.0])
    before = pf.particles.copy()
    pf.update(np.full(100, -np.inf))  # nothing possible: weights stay as they were
    assert np.all(np.isfinite(pf.weights)) and np.array_equal(pf.particles, before)
    pf.update(np.r_[np.zeros(99), np.nan])
    assert np.all(np.isfinite(pf.estimate().pose))


def test_rejected_measurements_are_counted_in_the_diagnostics():
    pf = ParticleFilter(100, update_min_d=0.0, seed=0)
    pf.initialize([0.0, 0.0, 0.0])
    pf.predict([0, 0, 0], [0.1, 0, 0])
    pf.update(np.full(100, -np.inf))
    pf.predict([0.1, 0, 0], [0.2, 0, 0])
    d = pf.diagnostics()
    assert (d.n_updates, d.n_rejected, d.n_predictions, d.predictions_since_update) == (0, 1, 2, 2)
    assert np.isnan(d.off_map) and d.effective_sample_size == pytest.approx(100)


def test_a_map_that_does_not_cover_the_robot_gives_neutral_finite_weights():
    model = FlowMatchingModel(field_map())  # 20 x 20 m; the robot is at (40, 40)
    pf = ParticleFilter(200, alpha=(0.05,) * 4, seed=1)
    pf.initialize([40.0, 40.0, 0.0], std=(0.5, 0.5, 0.1))
    obs = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 2.0, 1.0, 1.0]])
    ll = model.log_likelihood(pf.particles, obs)
    assert np.all(np.isfinite(ll)) and np.ptp(ll) == 0.0  # "empty" everywhere: no preference
    pf.predict([0, 0, 0], [0.5, 0, 0])
    pf.update(ll, len(obs))
    d = pf.diagnostics(extent=(0.0, 0.0, FIELD, FIELD))
    assert (
        np.all(np.isfinite(pf.estimate().pose))
        and d.off_map == pytest.approx(1.0)
        and d.n_updates == 1
    )


def test_a_run_without_odometry_still_localizes_a_robot_standing_still():
    # constant odometry: no motion, so updates must be asked for at every step
    model, rng = FlowMatchingModel(field_map()), np.random.default_rng(5)
    pf = ParticleFilter(1000, alpha=(0.05,) * 4, update_min_d=0.0, seed=2)
    truth = np.array([10.0, 10.0, 0.5])
    pf.initialize(truth + np.array([1.0, -1.0, 0.1]), std=(1.0, 1.0, 0.2))
    still = np.zeros(3)
    for _ in range(15):
        pf.predict(still, still)
        obs = crowd_around(truth, rng)
        pf.update(model.log_likelihood(pf.particles, obs), len(obs))
    # Measured: 0.06 m.
    assert np.hypot(*(pf.estimate().pose[:2] - truth[:2])) < 0.4
    assert pf.diagnostics().n_updates == 15


def test_nobody_in_view_for_a_while_spreads_the_particles_then_they_converge_again():
    model, rng = FlowMatchingModel(field_map()), np.random.default_rng(7)
    pf = ParticleFilter(1000, alpha=(0.05,) * 4, update_min_d=0.19, seed=3)
    pose = odom = np.array([3.0, 3.0, 0.7])
    pf.initialize(pose, std=(0.1, 0.1, 0.05))
    spread, errors = [], []
    for k in range(75):
        step = np.array([0.2 * np.cos(pose[2]), 0.2 * np.sin(pose[2]), 0.0])
        pf.predict(odom, odom + step)
        pose, odom = pose + step, odom + step
        if not 20 <= k < 50 and pf.wants_update:  # 30 steps (6 m) without anyone in view
            obs = crowd_around(pose, rng)
            pf.update(model.log_likelihood(pf.particles, obs), len(obs))
        spread.append(pf.diagnostics().position_spread)
        errors.append(float(np.hypot(*(pf.estimate().pose[:2] - pose[:2]))))
    assert spread[49] > 2 * spread[19]  # dead reckoning only: the cloud widens
    assert pf.diagnostics().predictions_since_update == 0
    assert np.all(np.isfinite(errors)) and max(errors[60:]) < 0.3


def test_filter_arguments_name_the_parameter():
    for kwargs, name in [
        ({"n_particles": 0}, "n_particles"),
        ({"alpha": (-1, 0, 0, 0)}, "alpha"),
        ({"update_min_d": -1}, "update_min_d"),
        ({"resample_threshold": 2}, "resample_threshold"),
        ({"recovery_alpha_slow": 0.5, "recovery_alpha_fast": 0.1}, "recovery_alpha"),
    ]:
        with pytest.raises(ValueError, match=name):
            ParticleFilter(random_pose=uniform_pose, **kwargs)
    with pytest.raises(InputError, match="random_pose"):
        ParticleFilter(recovery_alpha_slow=0.01, recovery_alpha_fast=0.2)


# ---------------------------------------------------------------- real crowds


def test_replay_on_zara01_beats_odometry(eth_ucy_scene: Callable[[str], Path]):
    tracks = read_tracks(eth_ucy_scene("zara01"))
    split = float(tracks.t.min()) + 0.6 * tracks.duration
    flow_map = CrowdMapper().fit(observations_from_tracks(tracks, until=split)).flow_map()
    # Calibrated odometry barely drifts over one pedestrian's walk, leaving the filter
    # nothing to correct; an uncalibrated robot's odometry (every error std ten times the
    # calibrated one, variances a hundred times) does drift, and the crowd must correct it.
    config = ReplayConfig(odometry=UNCALIBRATED)
    odometry, crowd = [], []
    for seed in range(4):
        result = replay_localize(tracks, flow_map, split, seed=seed, config=config)
        odometry.append(result.errors("odometry")["rmse"])
        crowd.append(result.errors("crowd")["rmse"])
        assert np.all(np.isfinite(result.crowd))
    print(
        f"zara01 track {result.track_id}: odometry {np.mean(odometry):.2f} m, "
        f"crowd {np.mean(crowd):.2f} m"
    )
    assert np.mean(crowd) < np.mean(odometry)


# ---------------------------------------------------------------- lidar and the experiment


ROOM = """
name: room
bounds: [0, 0, 12, 8]
walls:
  - [[0, 0], [12, 0], [12, 8], [0, 8], [0, 0]]
obstacles:
  - {name: pillar, circle: {center: [8, 5], radius: 0.5}}
  - {name: box, polygon: [[2, 5], [3, 5], [3, 6.5], [2, 6.5], [2, 5]]}
pedestrians:
  - name: far
    count: 1
    route: {loop: [[10.5, 1], [11, 1]], width: 0}
robot:
  starts: [[5, 3, 0.4]]
"""


def test_lidar_model_prefers_the_true_pose_on_an_empty_scene():
    from crowdmap.localization.lidar_model import LikelihoodFieldModel
    from crowdmap.sim.episode import CrowdEpisode
    from crowdmap.sim.occupancy import occupancy_grid
    from crowdmap.sim.scene import parse_scene

    scene = parse_scene(ROOM, "room.yaml")
    episode = CrowdEpisode(scene)
    obs, truth = episode.reset(seed=0)
    grid, occupied = occupancy_grid(scene)
    model = LikelihoodFieldModel(grid, occupied, episode.lidar_angles)
    assert model.n_beams == 60
    pose = truth.robot_pose
    shifts = np.array([[0, 0, 0], [0.3, 0, 0], [0, -0.3, 0], [0, 0, 0.1], [1, 1, 0.5]])
    ll = model.log_likelihood(pose + shifts, obs.lidar)
    assert int(np.argmax(ll)) == 0 and ll[0] > ll[1] + 2.0


def test_lidar_kernel_equals_the_numpy_formula():
    from crowdmap.localization.lidar_model import LikelihoodFieldModel
    from crowdmap.sim.occupancy import occupancy_grid
    from crowdmap.sim.scene import load_scene

    grid, occupied = occupancy_grid(load_scene("canteen"))
    angles = -np.pi + 2 * np.pi * np.arange(360) / 360
    model = LikelihoodFieldModel(grid, occupied, angles)
    rng = np.random.default_rng(4)
    poses = rng.uniform([-5, -5, -4], [105, 30, 4], (3000, 3))  # some off the map
    scan = rng.uniform(0.2, 10.5, 360)  # some at or beyond the maximum range
    r = scan[model.beams]
    use = r < model.max_range - 1e-6
    r, a = r[use], model.beam_angles[use]
    heading = poses[:, 2:3] + a
    x = poses[:, 0:1] + r * np.cos(heading)
    y = poses[:, 1:2] + r * np.sin(heading)
    rows, cols, inside = grid.cell_of(np.column_stack((x.ravel(), y.ravel())))
    d = np.where(inside, model.distance[rows, cols], model.max_distance)
    like = model.z_hit * np.exp(-(d**2) / (2 * model.sigma_hit**2)) + model.z_rand / model.max_range
    expect = np.log(like).reshape(len(poses), -1).sum(axis=1)
    got = model.log_likelihood(poses, scan)
    # The kernel's angle-sum identity may move a beam end across a cell edge by ~1e-15 m;
    # measured: all 3,000 equal bit for bit.
    assert np.mean(got == expect) > 0.99 and np.allclose(got, expect, rtol=0, atol=1e-9)
    with pytest.raises(InputError, match=r"ranges: expected the full scan of shape \(360,\)"):
        model.log_likelihood(poses, scan[:10])


@pytest.mark.slow
def test_short_localization_run_gives_finite_errors_and_crowd_beats_odometry():
    from crowdmap.experiments.localization import (
        METHODS,
        LocalizationConfig,
        run_localization,
        summarize,
    )
    from crowdmap.sim.scene import load_scene

    # In 120 s the calibrated odometry drifts too little for a correction to show; an
    # uncalibrated robot's odometry drifts, and the crowd filter must correct it.
    episode = EpisodeConfig(sensors=SensorConfig(odometry=UNCALIBRATED))
    config = LocalizationConfig(duration=120.0, mapping_duration=120.0, episode=episode)
    summary = summarize([run_localization(load_scene("fountain"), 0, config)])
    for method in METHODS:
        assert all(np.isfinite(v) for v in summary[method].values()), method
    print({m: round(summary[m]["mse"], 3) for m in METHODS})
    assert summary["crowd"]["mse"] < 0.8 * summary["odometry"]["mse"]


def test_kld_sampling_adapts_the_particle_count():
    def resample(pf: ParticleFilter) -> int:
        pf._resample_pending = True  # as after an update whose weights degenerated
        pf.predict([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        return pf.n_particles

    tight = ParticleFilter(2000, kld=(500, 2000), seed=0)
    tight.initialize([10.0, 10.0, 0.0], std=(0.05, 0.05, 0.02))
    assert resample(tight) == 500  # one bin or two: the minimum
    spread = ParticleFilter(500, kld=(500, 2000), random_pose=uniform_pose, seed=0)
    spread.initialize_global()
    assert resample(spread) == 2000  # hundreds of bins: the maximum
    # The filter keeps working with a changing count.
    pf = ParticleFilter(2000, alpha=(0.05,) * 4, kld=(300, 2000), seed=1)
    pf.initialize([6.0, 2.5, 0.5], std=(1.5, 1.5, 0.2))
    errors = drive(pf, 20)
    assert max(errors[2:]) < 0.3 and pf.n_particles < 2000
    with pytest.raises(InputError, match="kld"):
        ParticleFilter(kld=(600, 500))


def test_one_resample_per_low_ess_update():
    from crowdmap.localization.particle_filter import ParticleFilter

    pf = ParticleFilter(200, seed=3)
    pf.initialize((0.0, 0.0, 0.0), (1.0, 1.0, 0.1))
    odom = np.zeros(3)
    low_ess = 0
    for k in range(1, 41):
        now = np.array([0.05 * k, 0.0, 0.0])
        pf.predict(odom, now)
        odom = now
        if k % 10 == 0:  # a sharp measurement: the weights collapse, a resample is due
            pf.update(-((pf.particles[:, 0] - now[0]) ** 2) / (2 * 0.01**2))
            low_ess += pf.effective_sample_size < 0.5 * pf.n_particles
    pf.predict(odom, odom + np.array([0.01, 0.0, 0.0]))
    assert low_ess == 4
    assert pf.n_resamples == low_ess  # not one per prediction after each of them
