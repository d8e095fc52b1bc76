"""Flow matching (q_hat, q), held-out scores, map quality and the baseline maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from crowdmap import FlowMap, Grid, InputError
from crowdmap.baseline_maps import histogram_map, uninformed_map
from crowdmap.metrics import (
    HeldOutScore,
    direction_match,
    flow_match,
    held_out_score,
    map_quality,
)

PI = math.pi
NAN = math.nan


def map_from_cells(
    cells: dict[tuple[int, int], list[float]], shape=(2, 3), k=3, res=1.0, origin=(0.0, 0.0)
) -> FlowMap:
    """A map whose cell (r, c) holds the given directions, equal weights."""
    rows, cols = shape
    angle = np.full((rows, cols, k), np.nan)
    weight = np.full((rows, cols, k), np.nan)
    count = np.zeros((rows, cols, k), dtype=np.int64)
    cell_count = np.zeros((rows, cols), dtype=np.int64)
    for (r, c), dirs in cells.items():
        n = len(dirs)
        angle[r, c, :n] = dirs
        weight[r, c, :n] = 1.0 / n
        count[r, c, :n] = 10
        cell_count[r, c] = 10 * n
    return FlowMap(
        Grid(origin, res, shape),
        angle,
        np.where(np.isnan(angle), np.nan, 1.0),
        weight,
        count,
        cell_count,
    )


# ---------------------------------------------------------------- direction_match


def q_hat_of(theta_m: float) -> float:
    return (PI - theta_m) / PI


def test_direction_match_hand_computed():
    theta = np.array([0.0, 0.0, 0.0, PI, 0.3, 1.0, -2.0])
    dirs = np.array(
        [
            [0.0, NAN, NAN],  # exact: q_hat 1, n 1
            [PI / 2, NAN, NAN],  # 90 deg off
            [PI / 2, -PI / 4, NAN],  # nearest 45 deg, n 2
            [-PI + 0.1, 0.0, PI / 2],  # across +-pi: 0.1 rad, n 3
            [NAN, NAN, NAN],  # empty cell
            [1.0 + PI, NAN, NAN],  # opposite: q_hat 0
            [NAN, 2.0, NAN],  # NaN first slot; 2.0 vs -2.0 is 4.0 -> 2pi - 4
        ]
    )
    q_hat, q, n = direction_match(theta, dirs)
    expected_q_hat = [1.0, 0.5, 0.75, q_hat_of(0.1), 0.0, 0.0, q_hat_of(2 * PI - 4.0)]
    expected_n = [1, 1, 2, 3, 0, 1, 1]
    expected_q = [
        h / (1 + (m - 1) * 0.5) if m else 0.0
        for h, m in zip(expected_q_hat, expected_n, strict=True)
    ]
    np.testing.assert_allclose(q_hat, expected_q_hat, atol=1e-12)
    np.testing.assert_allclose(q, expected_q, atol=1e-12)
    np.testing.assert_array_equal(n, expected_n)
    assert n.dtype == np.int64
    assert q[2] == pytest.approx(0.75 / 1.5) and q[3] == pytest.approx(q_hat_of(0.1) / 2.0)


def test_direction_match_gamma():
    theta = np.array([0.0])
    dirs = np.array([[0.0, PI / 2, PI, -PI / 2]])
    for gamma, expected in [(0.0, 1.0), (0.5, 1 / 2.5), (1.0, 1 / 4)]:
        _, q, _ = direction_match(theta, dirs, gamma=gamma)
        assert q[0] == pytest.approx(expected)


# ---------------------------------------------------------------- flow_match / held_out_score

FM = map_from_cells({(0, 0): [0.0], (0, 1): [PI / 2, PI], (1, 2): [PI / 4, -PI / 2, PI]})
OBS = np.array(
    [
        [0.5, 0.5, 1.0, 0.0],  # cell (0, 0), exact
        [0.2, 0.9, 1.0, PI / 2],  # cell (0, 0), 90 deg
        [1.5, 0.5, 1.0, -3 * PI / 4],  # cell (0, 1): nearest pi, 45 deg, n 2
        [2.5, 1.5, 1.0, 0.0],  # cell (1, 2): nearest pi/4, n 3
        [0.5, 1.5, 1.0, 0.0],  # cell (1, 0): no directions
        [-0.5, 0.5, 1.0, 0.0],  # off the map (west)
        [0.5, 2.0, 1.0, 0.0],  # off the map (north edge is exclusive)
    ]
)
EXP_Q_HAT = np.array([1.0, 0.5, 0.75, 0.75, 0.0, 0.0, 0.0])
EXP_N = np.array([1, 1, 2, 3, 0, 0, 0])
EXP_Q = np.array([1.0, 0.5, 0.75 / 1.5, 0.75 / 2.0, 0.0, 0.0, 0.0])


def test_flow_match_hand_computed():
    q_hat, q, n = flow_match(FM, OBS)
    np.testing.assert_allclose(q_hat, EXP_Q_HAT, atol=1e-12)
    np.testing.assert_allclose(q, EXP_Q, atol=1e-12)
    np.testing.assert_array_equal(n, EXP_N)


def test_held_out_score_fields():
    score = held_out_score(FM, OBS)
    assert isinstance(score, HeldOutScore)
    assert score.q_hat == pytest.approx(EXP_Q_HAT.mean())
    assert score.q == pytest.approx(EXP_Q.mean())
    assert score.coverage == pytest.approx(4 / 7)
    assert score.n_observations == 7
    assert score.mean_directions == pytest.approx((1 + 2 + 3) / 3)
    d = score.as_dict()
    assert set(d) == {
        "q_hat",
        "q",
        "coverage",
        "n_observations",
        "mean_directions",
        "n_slow",
        "nll",
        "nll_mapped",
    }
    assert d["n_observations"] == 7 and d["q"] == score.q
    obs = np.asarray(OBS, dtype=float)
    nll = -FM.log_density(obs[:, :2], obs[:, 2], obs[:, 3])
    assert score.nll == pytest.approx(nll.mean())


def test_held_out_score_gamma_and_errors():
    score = held_out_score(FM, OBS, gamma=0.0)
    assert score.q == pytest.approx(score.q_hat)
    with pytest.raises(InputError, match=r"^observations:"):
        held_out_score(FM, np.empty((0, 4)))
    with pytest.raises(InputError, match=r"^observations:"):
        held_out_score(FM, OBS[:, :3])
    with pytest.raises(InputError, match=r"^observations:"):
        held_out_score(FM, np.array([[0.5, 0.5, 1.0, NAN]]))
    with pytest.raises(InputError, match=r"^gamma:"):
        flow_match(FM, OBS, gamma=-0.5)
    with pytest.raises(InputError, match=r"^gamma:"):
        flow_match(FM, OBS, gamma=math.inf)
    with pytest.raises(InputError, match=r"^min_speed:"):
        held_out_score(FM, OBS, min_speed=NAN)  # would have left nothing out
    with pytest.raises(InputError, match=r"^dt:"):
        held_out_score(FM, OBS, dt=0.0)


def test_held_out_score_of_an_empty_map():
    empty = map_from_cells({})
    score = held_out_score(empty, OBS)
    assert score.q == 0.0 and score.q_hat == 0.0 and score.coverage == 0.0
    assert score.mean_directions == 0.0


# ---------------------------------------------------------------- map_quality

REF = map_from_cells(
    {(0, 0): [0.0], (0, 1): [PI / 2], (0, 2): [-3 * PI / 4], (1, 1): [PI], (1, 2): [0.3]}
)


def test_map_quality_of_the_reference_itself():
    result = map_quality(REF, REF)
    quality, loss = result.q_hat, result.loss
    assert quality == 1.0
    has = REF.n_modes > 0
    assert loss.shape == REF.grid.shape
    np.testing.assert_array_equal(loss[has], 0.0)
    assert np.all(np.isnan(loss[~has]))


def test_map_quality_of_a_multimodal_reference_itself():
    ref = map_from_cells({(0, 0): [0.0, PI], (1, 1): [PI / 4, -PI / 2, 3.0]})
    result = map_quality(ref, ref)
    quality, loss = result.q_hat, result.loss
    assert quality == 1.0
    # q charges the map's own direction counts: 2 directions -> 1/1.5, 3 -> 1/2.
    assert result.q == pytest.approx((1 / 1.5 + 1 / 2) / 2)
    assert loss[0, 0] == 0.0 and loss[1, 1] == 0.0
    assert np.isnan(loss[0, 1])


def test_map_quality_of_the_reversed_map_is_zero():
    reversed_angle = np.where(
        np.isnan(REF.mode_angle), np.nan, np.pi - np.mod(-REF.mode_angle, 2 * np.pi)
    )
    # pi - mod(-a, 2pi) == wrap(a + pi)
    reversed_map = FlowMap(
        REF.grid, reversed_angle, REF.mode_speed, REF.mode_weight, REF.mode_count, REF.cell_count
    )
    result = map_quality(reversed_map, REF)
    quality, loss = result.q_hat, result.loss
    assert quality == pytest.approx(0.0, abs=1e-12)
    has = REF.n_modes > 0
    np.testing.assert_allclose(loss[has], 1.0, atol=1e-12)
    assert np.all(np.isnan(loss[~has]))


def test_map_quality_weights_and_missing_cells():
    ref = map_from_cells({(0, 0): [0.0, PI / 2], (0, 1): [0.0]})
    ref.mode_weight[0, 0, :2] = [0.75, 0.25]
    fm = map_from_cells({(0, 0): [0.0]})  # (0, 1) has no directions
    result = map_quality(fm, ref)
    quality, loss = result.q_hat, result.loss
    cell00 = 0.75 * 1.0 + 0.25 * 0.5
    assert loss[0, 0] == pytest.approx(1 - cell00)
    assert loss[0, 1] == pytest.approx(1.0)
    assert quality == pytest.approx((cell00 + 0.0) / 2)


def test_map_quality_across_grids():
    # The reference is looked up at its cell centres in a map of another resolution.
    ref = map_from_cells({(0, 0): [0.0], (1, 2): [PI / 2]}, shape=(2, 3), res=1.0)
    fine = np.full((4, 6, 1), np.nan)
    fine[:2, :2, 0] = 0.0  # covers ref cell (0, 0), centre (0.5, 0.5)
    fine[2:, 4:, 0] = PI  # covers ref cell (1, 2), centre (2.5, 1.5): 90 deg off
    fm = FlowMap(
        Grid((0.0, 0.0), 0.5, (4, 6)),
        fine,
        fine,
        np.where(np.isnan(fine), NAN, 1.0),
        np.zeros((4, 6, 1)),
        np.zeros((4, 6)),
    )
    result = map_quality(fm, ref)
    quality, loss = result.q_hat, result.loss
    assert loss[0, 0] == 0.0 and loss[1, 2] == pytest.approx(0.5)
    assert quality == pytest.approx(0.75)


def test_map_quality_needs_reference_modes():
    with pytest.raises(InputError, match=r"^reference:"):
        map_quality(REF, map_from_cells({}))


# ---------------------------------------------------------------- baselines

EIGHT = {0.0, PI / 4, PI / 2, 3 * PI / 4, PI, -3 * PI / 4, -PI / 2, -PI / 4}


def test_uninformed_map_has_eight_directions_where_modes_are():
    base = uninformed_map(REF)
    has = REF.n_modes > 0
    assert base.max_modes == 8
    np.testing.assert_array_equal(base.n_modes, np.where(has, 8, 0))
    for r, c in zip(*np.nonzero(has), strict=True):
        np.testing.assert_allclose(np.sort(base.mode_angle[r, c]), sorted(EIGHT), atol=1e-15)
        np.testing.assert_allclose(base.mode_weight[r, c], 1 / 8)
        assert base.mode_weight[r, c].sum() == pytest.approx(1.0)
    assert np.all(np.isnan(base.mode_angle[~has])) and np.all(np.isnan(base.mode_weight[~has]))
    assert base.grid == REF.grid
    np.testing.assert_array_equal(base.cell_count, REF.cell_count)
    assert np.all(base.mode_angle[has] > -PI) and np.all(base.mode_angle[has] <= PI)
    # Any direction is within 22.5 deg of one of eight: q_hat >= 7/8 but q = q_hat / 4.5.
    q_hat, q, n = flow_match(base, OBS[:4])
    assert np.all(q_hat >= 7 / 8 - 1e-12) and np.all(n == 8)
    np.testing.assert_allclose(q, q_hat / 4.5)


def test_histogram_map_picks_the_most_frequent_sector():
    like = map_from_cells({(0, 0): [0.0], (0, 1): [0.0], (0, 2): [1.0], (1, 0): [2.0]})
    obs = np.array(
        [
            # cell (0, 0): 3 x about north (1.5..1.7 rad), 2 x east
            [0.1, 0.1, 1.0, 1.5],
            [0.2, 0.3, 1.0, 1.6],
            [0.9, 0.9, 1.0, 1.7],
            [0.5, 0.5, 1.0, 0.0],
            [0.5, 0.5, 1.0, 0.1],
            # cell (0, 1): west from both sides of +-pi (3.1 and -3.1 are one sector)
            [1.5, 0.5, 1.0, 3.1],
            [1.5, 0.5, 1.0, -3.1],
            [1.5, 0.5, 1.0, -PI / 2],
            # cell (0, 2): a tie between east and north-east goes to the smaller sector
            [2.5, 0.5, 1.0, PI / 4],
            [2.5, 0.5, 1.0, 0.0],
            # cell (1, 1): observations but no modes in `like`
            [1.5, 1.5, 1.0, 0.0],
            # off the map
            [10.0, 10.0, 1.0, 0.0],
        ]
    )
    hist = histogram_map(obs, like)
    assert hist.max_modes == 1
    assert hist.mode_angle[0, 0, 0] == PI / 2 and hist.mode_count[0, 0, 0] == 3
    assert hist.mode_angle[0, 1, 0] == PI and hist.mode_count[0, 1, 0] == 2
    assert hist.mode_angle[0, 2, 0] == 0.0 and hist.mode_count[0, 2, 0] == 1
    # Cells without modes in `like`, or with modes but no observations, stay empty.
    assert np.isnan(hist.mode_angle[1, 1, 0]) and np.isnan(hist.mode_angle[1, 0, 0])
    np.testing.assert_array_equal(hist.n_modes, [[1, 1, 1], [0, 0, 0]])
    has = hist.n_modes > 0
    np.testing.assert_array_equal(hist.mode_weight[has, 0], 1.0)
    assert hist.grid == like.grid


def test_histogram_map_rejects_bad_observations():
    with pytest.raises(InputError, match=r"^observations:"):
        histogram_map(np.zeros((3, 3)), REF)


def test_held_out_score_leaves_out_slow_observations():
    fm = map_from_cells({(0, 0): [0.0]})
    obs = np.array([[0.5, 0.5, 1.0, 0.0], [0.5, 0.5, 0.1, PI], [0.5, 0.5, 0.04, PI]])
    all_ = held_out_score(fm, obs)
    fast = held_out_score(fm, obs, min_speed=0.2, dt=1.0)
    assert all_.n_observations == 3 and all_.n_slow == 0
    assert fast.n_observations == 1 and fast.n_slow == 2 and fast.q_hat == 1.0
    # With dt = 0.25 s, 0.1 m is 0.4 m/s: only the slowest is left out.
    assert held_out_score(fm, obs, min_speed=0.2, dt=0.25).n_slow == 1


def test_trajectory_errors_by_hand():
    from crowdmap.metrics import trajectory_errors

    truth = np.zeros((4, 3))
    estimate = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.5], [0.0, 0.5, -0.5], [0.6, 0.8, PI]])
    e = trajectory_errors(estimate, truth)
    assert e["mse"] == pytest.approx((0 + 25 + 0.25 + 1) / 4)
    assert e["rmse"] == pytest.approx(np.sqrt(26.25 / 4))
    assert e["final_error"] == pytest.approx(1.0)
    assert e["heading_error"] == pytest.approx((0 + 0.5 + 0.5 + PI) / 4)
    assert e["share_above_1m"] == 0.25
    with pytest.raises(InputError, match="estimate, truth"):
        trajectory_errors(estimate[:2], truth)
    with pytest.raises(InputError, match="estimate, truth: expected at least one pose"):
        trajectory_errors(np.zeros((0, 3)), np.zeros((0, 3)))
