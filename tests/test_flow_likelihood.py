"""The mixture flow measurement model: kernel against numpy, preferences, tempering."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from crowdmap import CrowdMapper, FlowMap, Grid, InputError
from crowdmap.localization.flow_model import FlowMatchingModel


def corridor_map(seed: int = 0) -> FlowMap:
    """A 10 x 6 m field: east flow in the south half (98 % east / 2 % west in one
    column), north flow in the north half, the far east column watched but empty."""
    rng = np.random.default_rng(seed)
    n = 6000
    xy = rng.uniform((0, 0), (9, 6), (n, 2))
    north = xy[:, 1] >= 3
    theta = np.where(north, np.pi / 2, 0.0) + rng.vonmises(0.0, 10.0, n)
    west = (~north) & (rng.uniform(size=n) < 0.02)
    theta = np.angle(np.exp(1j * np.where(west, theta + np.pi, theta)))
    speed = np.abs(rng.normal(np.where(north, 0.8, 1.4), 0.15))
    mapper = CrowdMapper(extent=(0, 0, 10, 6), seed=seed).fit(np.column_stack((xy, speed, theta)))
    for x in np.arange(0.5, 10, 1.0):
        for y in np.arange(0.5, 6, 1.0):
            mapper.watch((x, y), 0.1, 100.0)
    return mapper.flow_map()


def reference(model: FlowMatchingModel, poses: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """The documented formula in numpy, through FlowMap.log_density (another code path)."""
    fm = model.flow_map
    eps = model.floor
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0:1] + c * obs[None, :, 0] - s * obs[None, :, 1]
    y = poses[:, 1:2] + s * obs[None, :, 0] + c * obs[None, :, 1]
    phi = np.angle(np.exp(1j * (obs[None, :, 3] + poses[:, 2:3])))
    xy = np.column_stack((x.ravel(), y.ravel()))
    speed = np.broadcast_to(obs[None, :, 2], x.shape).ravel()
    log_ref = fm.reference_log_density(speed)
    log_c = fm.log_density(xy, speed, phi.ravel())
    slow = speed < model.min_speed
    log_c = np.where(slow, log_ref, log_c)
    rows, cols, inside = fm.grid.cell_of(xy)
    rho = model.presence_ratio[rows, cols]
    watched = inside & np.isfinite(rho)
    ratio = np.log((1 - eps) * np.nan_to_num(rho) * np.exp(log_c - log_ref) + eps)
    term = np.where(watched, ratio, model.unwatched).reshape(x.shape)
    return term.sum(axis=1) * model.effective_count(obs) / obs.shape[0]


@pytest.mark.parametrize("presence", [False, True])
def test_kernel_equals_the_numpy_formula_on_random_poses(presence: bool):
    fm = corridor_map()
    model = FlowMatchingModel(fm, presence=presence)
    rng = np.random.default_rng(1)
    poses = np.column_stack(
        (rng.uniform(-3, 13, 3000), rng.uniform(-3, 9, 3000), rng.uniform(-np.pi, np.pi, 3000))
    )
    obs = np.column_stack(
        (
            rng.uniform(-4, 4, 40),
            rng.uniform(-4, 4, 40),
            rng.uniform(0.0, 2.5, 40),
            rng.uniform(-np.pi, np.pi, 40),
        )
    )
    obs[:3, 2] = 0.05  # slow: presence only
    got = model.log_likelihood(poses, obs)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, reference(model, poses, obs), rtol=1e-9, atol=1e-9)
    # partly off the map, partly on: both kinds were scored
    off = np.all((poses[:, :2] < -2) | (poses[:, :2] > [12, 8]), axis=1)
    assert np.any(off) and len(np.unique(np.round(got, 6))) > 1000


def test_kernel_equals_numpy_on_a_format_1_map():
    fm = corridor_map()
    old = FlowMap(
        fm.grid, fm.mode_angle, fm.mode_speed, fm.mode_weight, fm.mode_count, fm.cell_count
    )
    model = FlowMatchingModel(old)
    rng = np.random.default_rng(2)
    poses = np.column_stack(
        (rng.uniform(-2, 12, 500), rng.uniform(-2, 8, 500), rng.normal(0, 1, 500))
    )
    obs = np.column_stack((rng.normal(0, 2, (20, 2)), rng.uniform(0, 2, 20), rng.normal(0, 2, 20)))
    np.testing.assert_allclose(
        model.log_likelihood(poses, obs), reference(model, poses, obs), rtol=1e-9, atol=1e-9
    )


def test_no_observations_and_defaults():
    model = FlowMatchingModel(corridor_map())
    assert model.score == "mixture" and model.floor == 0.1
    np.testing.assert_array_equal(model.log_likelihood(np.zeros((4, 3)), np.empty((0, 4))), 0.0)
    assert model.effective_count(np.empty((0, 4))) == 0.0


def with_98_2_pairs(fm: FlowMap) -> FlowMap:
    """`fm` with every southern mapped cell holding modes east (98 %) and west (2 %)."""
    angle, weight = fm.mode_angle.copy(), fm.mode_weight.copy()
    speed, count = fm.mode_speed.copy(), fm.mode_count.copy()
    kappa, std = fm.mode_kappa.copy(), fm.mode_speed_std.copy()
    south = np.zeros(fm.grid.shape, bool)
    south[:3, :9] = True
    for arr, values in (
        (angle, (0.0, np.pi)),
        (weight, (0.98, 0.02)),
        (speed, (1.4, 1.4)),
        (count, (98, 2)),
        (kappa, (10.0, 10.0)),
        (std, (0.15, 0.15)),
    ):
        arr[south, :2] = values
        arr[south, 2:] = 0 if arr is count else np.nan
    return dataclasses.replace(
        fm,
        mode_angle=angle,
        mode_weight=weight,
        mode_speed=speed,
        mode_count=count,
        mode_kappa=kappa,
        mode_speed_std=std,
    )


def test_weights_matter_where_the_calibrated_score_is_ambiguous():
    # Robot at (4, 1.5) facing east sees people walking west (robot frame pi) in the
    # south half, where 98 % walk east and 2 % west. Heading 0 is the truth only if people
    # walk east: the calibrated score sees both modes and barely distinguishes the
    # headings; the mixture weighs the 2 % mode as 2 %.
    fm = with_98_2_pairs(corridor_map())
    rng = np.random.default_rng(3)
    obs = np.column_stack(
        (rng.uniform(-1, 1, (12, 2)), rng.normal(1.4, 0.1, 12), rng.normal(0.0, 0.1, 12))
    )
    truth = np.array([4.0, 1.5, 0.0])
    flipped = np.array([4.0, 1.5, np.pi])  # same place, people then walk west
    shifted = [truth + np.array([dx, dy, 0.0]) for dx, dy in ((0, 3.0), (0, -2.0), (6.0, 0))]
    poses = np.vstack([truth, flipped, *shifted])
    # one walker per movement (persistence 1): the score's shape, not its tempering
    mixture = FlowMatchingModel(fm, persistence=1.0).log_likelihood(poses, obs)
    calibrated = FlowMatchingModel(fm, score="calibrated").log_likelihood(poses, obs)
    assert calibrated[0] - calibrated[1] < 0.5 * (mixture[0] - mixture[1])
    assert np.argmax(mixture) == 0
    assert mixture[0] - mixture[1] > 3.0
    assert np.all(mixture[0] > mixture[2:] + 1.0)


def test_watched_empty_cell_scores_lower_than_never_watched():
    grid = Grid((0.0, 0.0), 1.0, (1, 3))
    nan = np.full((1, 3, 1), np.nan)
    one = nan.copy()
    one[0, 0, 0] = 0.0
    speed = np.where(np.isnan(one), np.nan, 1.0)
    fm = FlowMap(
        grid,
        one,
        speed,
        np.where(np.isnan(one), np.nan, 1.0),
        np.where(np.isnan(one), 0, 50).astype(np.int64),
        np.array([[50, 0, 0]]),
        coverage=np.array([[100.0, 100.0, 0.0]]),
    )
    obs = np.array([[0.0, 0.0, 1.0, 0.0]])
    poses = [[0.5, 0.5, 0.0], [1.5, 0.5, 0.0], [2.5, 0.5, 0.0], [9.0, 0.5, 0.0]]
    for unwatched in (0.0, -1.0):  # neutral, and the default
        model = FlowMatchingModel(fm, presence=True, unwatched=unwatched, persistence=1.0)
        busy, empty, unseen, off = model.log_likelihood(poses, obs)
        assert empty < unseen == off == unwatched < busy
        assert empty >= np.log(model.floor)  # low but finite
    # without the presence ratio (the default) a watched cell without modes is neutral
    busy, empty, unseen, off = FlowMatchingModel(fm, persistence=1.0).log_likelihood(poses, obs)
    assert unseen == off == -1.0 < empty == 0.0 < busy


def test_by_default_the_score_does_not_count_heads():
    # the same modes with other counts and watch times: the default scores them alike,
    # the presence ratio does not
    fm = corridor_map()
    rng = np.random.default_rng(7)
    busier = dataclasses.replace(
        fm,
        cell_count=fm.cell_count * rng.integers(1, 5, fm.cell_count.shape),
        coverage=fm.coverage * rng.uniform(0.5, 2.0, fm.coverage.shape),
    )
    poses = np.column_stack(
        (rng.uniform(0, 10, 200), rng.uniform(0, 6, 200), rng.uniform(-np.pi, np.pi, 200))
    )
    obs = np.column_stack(
        (rng.uniform(-2, 2, (15, 2)), rng.uniform(0.3, 2.0, 15), rng.uniform(-np.pi, np.pi, 15))
    )
    plain = [FlowMatchingModel(m).log_likelihood(poses, obs) for m in (fm, busier)]
    np.testing.assert_array_equal(plain[0], plain[1])
    counted = [FlowMatchingModel(m, presence=True).log_likelihood(poses, obs) for m in (fm, busier)]
    assert np.max(np.abs(counted[0] - counted[1])) > 0.1


def test_format_1_maps_count_cells_with_observations_as_watched():
    fm = corridor_map()
    old = FlowMap(
        fm.grid, fm.mode_angle, fm.mode_speed, fm.mode_weight, fm.mode_count, fm.cell_count
    )
    rho = FlowMatchingModel(old).presence_ratio
    np.testing.assert_array_equal(np.isfinite(rho), fm.cell_count > 0)


def test_duplicating_a_group_does_not_sharpen_the_likelihood():
    fm = corridor_map()
    model = FlowMatchingModel(fm)
    rng = np.random.default_rng(4)
    one = np.array([[1.0, 0.5, 1.4, 0.0]])
    group = one + np.column_stack((rng.normal(0, 0.2, (10, 2)), rng.normal(0, 0.05, (10, 2))))
    poses = np.column_stack((rng.uniform(0, 9, 400), rng.uniform(0, 6, 400), rng.normal(0, 1, 400)))
    alone = model.log_likelihood(poses, one)
    together = model.log_likelihood(poses, group)
    assert model.effective_count(group) == 1.0 / model.persistence
    # ten people walking together weigh about as much as one, not ten times as much
    assert np.ptp(together) < 1.5 * np.ptp(alone)
    untempered = FlowMatchingModel(fm, group_radius=0.0, persistence=1.0)
    assert untempered.effective_count(group) == 10.0
    assert np.ptp(untempered.log_likelihood(poses, group)) > 5 * np.ptp(alone)


def test_effective_count_counts_separate_walkers():
    model = FlowMatchingModel(corridor_map(), persistence=1.0)
    obs = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.5, 0.0, 1.05, 0.05],  # walks with the first
            [0.0, 0.5, 1.0, np.pi],  # close, but the other way
            [5.0, 0.0, 1.0, 0.0],  # same velocity, far away
        ]
    )
    assert model.effective_count(obs) == 3.0
    # a walker keeps its heading for `persistence` seconds: its movements count 1 / that
    slow = FlowMatchingModel(corridor_map(), persistence=2.0)
    assert slow.effective_count(obs) == 1.5
    poses = np.array([[1.0, 1.0, 0.0], [2.0, 3.0, 1.0]])
    np.testing.assert_allclose(
        slow.log_likelihood(poses, obs), 0.5 * model.log_likelihood(poses, obs)
    )


@pytest.mark.parametrize("score", ["mixture", "calibrated", "paper"])
def test_movements_over_a_longer_window_score_as_their_speed(score: str):
    """l is metres walked over the tracker's window: with dt = 2 s, movements of 2.8 m
    score as those of 1.4 m over 1 s (speeds against the map's m/s, and the slow
    cut-off), and each counts dt / persistence of a walker's evidence."""
    fm = corridor_map()
    rng = np.random.default_rng(5)
    obs = np.column_stack(
        (rng.uniform(0, 8, (20, 2)), rng.uniform(0.05, 1.6, 20), rng.choice([0.0, np.pi], 20))
    )
    poses = np.column_stack((rng.uniform(0, 9, 50), rng.uniform(0, 6, 50), rng.normal(0, 1, 50)))
    per_second = FlowMatchingModel(fm, score=score, persistence=4.0)
    longer = obs.copy()
    longer[:, 2] *= 2.0
    over_two = FlowMatchingModel(fm, score=score, persistence=4.0, dt=2.0)
    expected = per_second.log_likelihood(poses, obs)
    if score == "mixture":
        expected = 2.0 * expected  # 2 s of walking per movement: twice the evidence
        assert over_two.effective_count(longer) == 2.0 * per_second.effective_count(obs)
    np.testing.assert_allclose(over_two.log_likelihood(poses, longer), expected, rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"score": "best"}, "score"),
        ({"floor": 0.0}, "floor"),
        ({"floor": 1.0}, "floor"),
        ({"presence_prior": 0.0}, "presence_prior"),
        ({"group_radius": -1.0}, "group_radius"),
        ({"group_speed": np.nan}, "group_speed"),
        ({"min_speed": -0.1}, "min_speed"),
        ({"persistence": 0.5}, "persistence"),
        ({"persistence": np.inf}, "persistence"),
        ({"unwatched": 0.5}, "unwatched"),
        ({"unwatched": -5.0}, "unwatched"),
        ({"dt": 0.0}, "dt"),
    ],
)
def test_bad_parameters(kwargs, name: str):
    with pytest.raises(InputError, match=rf"^{name}:"):
        FlowMatchingModel(corridor_map(), **kwargs)


def test_bad_observations():
    model = FlowMatchingModel(corridor_map())
    with pytest.raises(InputError, match=r"^observations:"):
        model.log_likelihood(np.zeros((1, 3)), [[0.0, 0.0, -1.0, 0.0]])
    with pytest.raises(InputError, match=r"^poses:"):
        model.log_likelihood(np.zeros((1, 2)), [[0.0, 0.0, 1.0, 0.0]])
    with pytest.raises(InputError, match=r"^observations:"):
        model.effective_count([[0.0, 0.0, np.nan, 0.0]])
