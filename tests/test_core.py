"""The compiled `crowdmap._core.kmeans_cells` contract (see python/crowdmap/_core.pyi)."""

from __future__ import annotations

import numpy as np
import pytest
from crowdmap import _core
from crowdmap.geometry import wrap_angle


def blobs(rng: np.random.Generator, centers, sizes, spread: float = 0.05) -> np.ndarray:
    return np.concatenate(
        [c + rng.normal(0.0, spread, (n, 2)) for c, n in zip(centers, sizes, strict=True)]
    )


def batch(cells: list[np.ndarray]):
    points = np.concatenate(cells) if cells else np.empty((0, 2))
    offsets = np.zeros(len(cells) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([c.shape[0] for c in cells])
    return np.ascontiguousarray(points, dtype=np.float64), offsets


@pytest.fixture(scope="module")
def cells() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [
        blobs(rng, [(1.2, 0.0), (-1.2, 0.0)], [30, 20]),  # two flows
        rng.normal(0.0, 1.0, (7, 2)),
        np.array([[0.5, 0.5], [0.6, 0.4]]),  # fewer points than max_k
        np.empty((0, 2)),  # an empty cell
        blobs(rng, [(0, 1), (1, 0), (0, -1), (-1, 0)], [40, 30, 20, 10]),
        np.array([[1.0, 1.0]] * 5),  # duplicates only
    ]


MAX_K = 4
SEEDS = np.array([11, 12, 13, 14, 15, 16], dtype=np.uint64)


@pytest.fixture(scope="module")
def result(cells):
    points, offsets = batch(cells)
    return _core.kmeans_cells(points, offsets, SEEDS, MAX_K, 3, 100)


def test_without_selection_every_k_is_computed_and_the_largest_reported(result, cells):
    *_, k = result
    assert k.dtype == np.int64
    np.testing.assert_array_equal(k, [min(MAX_K, pts.shape[0]) for pts in cells])


def test_elbow_rule_stops_early_and_agrees_with_select_k(cells):
    points, offsets = batch(cells)
    full = _core.kmeans_cells(points, offsets, SEEDS, MAX_K, 3, 100)
    n = np.diff(offsets)
    busy = n > 0
    for selection in ("mean", "paper", "bic"):
        wss, _, counts, _, k = _core.kmeans_cells(
            points, offsets, SEEDS, MAX_K, 3, 100, selection=selection
        )
        np.testing.assert_array_equal(k[~busy], 0)
        np.testing.assert_array_equal(k[busy], _core.select_k(full[0][busy], n[busy], selection))
        for i, ki in enumerate(k):
            # Every K up to the chosen one is identical to the full run ...
            np.testing.assert_array_equal(wss[i, :ki], full[0][i, :ki])
            np.testing.assert_array_equal(counts[i, :ki], full[2][i, :ki])
            # ... and a threshold rule looks at most one K further.
            if selection != "bic":
                assert np.all(np.isnan(wss[i, ki + 1 :]))


def test_select_k_rules_on_hand_made_wss():
    wss = np.array([[40.0, 8.0, 7.0], [40.0, 35.0, 1.0], [40.0, 8.0, 0.4], [3.0, 0.0, np.nan]])
    n = np.array([20, 20, 20, 2])
    np.testing.assert_array_equal(_core.select_k(wss, n, "mean"), [2, 1, 2, 2])
    np.testing.assert_array_equal(_core.select_k(wss, n, "paper"), [2, 1, 3, 2])
    np.testing.assert_array_equal(_core.select_k(wss, n, None), [3, 3, 3, 2])
    with pytest.raises(ValueError, match="selection"):
        _core.select_k(wss, n, "elbow")
    with pytest.raises(ValueError, match="n"):
        _core.select_k(wss, np.array([20, 20, 20, 0]), "mean")


def test_shapes_and_dtypes(result, cells):
    wss, centers, counts, mean_norm, _ = result
    c = len(cells)
    assert wss.shape == (c, MAX_K) and wss.dtype == np.float64
    assert centers.shape == (c, MAX_K, MAX_K, 2) and centers.dtype == np.float64
    assert counts.shape == (c, MAX_K, MAX_K) and counts.dtype == np.int64
    assert mean_norm.shape == (c, MAX_K, MAX_K) and mean_norm.dtype == np.float64


def test_nan_where_k_exceeds_points(result, cells):
    wss, centers, counts, mean_norm, _ = result
    for i, pts in enumerate(cells):
        n = pts.shape[0]
        for k in range(1, MAX_K + 1):
            if k > n:
                assert np.isnan(wss[i, k - 1]), (i, k)
                assert np.all(np.isnan(centers[i, k - 1])), (i, k)
                assert np.all(counts[i, k - 1] == 0), (i, k)
                assert np.all(np.isnan(mean_norm[i, k - 1])), (i, k)
            else:
                assert np.isfinite(wss[i, k - 1]) and wss[i, k - 1] >= 0, (i, k)
                # Slots j >= K are unused.
                assert np.all(np.isnan(centers[i, k - 1, k:])), (i, k)
                assert np.all(counts[i, k - 1, k:] == 0), (i, k)
                assert np.all(np.isfinite(centers[i, k - 1, :k])), (i, k)


def test_counts_sum_to_n_and_are_ordered(result, cells):
    _, _, counts, _, _ = result
    for i, pts in enumerate(cells):
        n = pts.shape[0]
        for k in range(1, min(n, MAX_K) + 1):
            c = counts[i, k - 1, :k]
            assert c.sum() == n, (i, k)
            assert np.all(c >= 0)
            assert np.all(np.diff(c) <= 0), (i, k, c)  # decreasing count


def test_k1_is_the_mean(result, cells):
    wss, centers, counts, mean_norm, _ = result
    for i, pts in enumerate(cells):
        if pts.shape[0] == 0:
            continue
        mean = pts.mean(axis=0)
        np.testing.assert_allclose(centers[i, 0, 0], mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(wss[i, 0], np.sum((pts - mean) ** 2), rtol=1e-10, atol=1e-12)
        assert counts[i, 0, 0] == pts.shape[0]
        np.testing.assert_allclose(mean_norm[i, 0, 0], np.hypot(*pts.T).mean(), rtol=1e-12)


def test_wss_is_that_of_the_nearest_centre_assignment(result, cells):
    # For each K the WSS is that of assigning every point to its nearest returned centre, and
    # never above the K = 1 spread.
    wss, centers, _, _, _ = result
    for i, pts in enumerate(cells):
        for k in range(2, min(pts.shape[0], MAX_K) + 1):
            ctr = centers[i, k - 1, :k]
            d2 = np.sum((pts[:, None, :] - ctr[None]) ** 2, axis=2)
            np.testing.assert_allclose(wss[i, k - 1], d2.min(axis=1).sum(), rtol=1e-9, atol=1e-12)
            assert wss[i, k - 1] <= wss[i, 0] + 1e-12


def test_separated_blobs_are_found(result):
    wss, centers, counts, mean_norm, _ = result
    np.testing.assert_array_equal(counts[0, 1, :2], [30, 20])
    np.testing.assert_allclose(centers[0, 1, 0], [1.2, 0.0], atol=0.05)
    np.testing.assert_allclose(centers[0, 1, 1], [-1.2, 0.0], atol=0.05)
    np.testing.assert_allclose(mean_norm[0, 1, :2], [1.2, 1.2], atol=0.05)
    assert wss[0, 1] < 0.05 * wss[0, 0]
    np.testing.assert_array_equal(counts[4, 3], [40, 30, 20, 10])
    np.testing.assert_allclose(centers[4, 3], [(0, 1), (1, 0), (0, -1), (-1, 0)], atol=0.05)
    # Duplicates: zero spread for every K.
    np.testing.assert_array_equal(wss[5, :], 0.0)


def test_deterministic_for_a_seed(cells, result):
    points, offsets = batch(cells)
    again = _core.kmeans_cells(points, offsets, SEEDS, MAX_K, 3, 100)
    for a, b in zip(result, again, strict=True):
        assert a.tobytes() == b.tobytes()


def test_cell_result_independent_of_batch(cells, result):
    # Each cell alone, and the batch reversed, give the same bits for every cell.
    for i, pts in enumerate(cells):
        p, o = batch([pts])
        alone = _core.kmeans_cells(p, o, SEEDS[i : i + 1], MAX_K, 3, 100)
        for a, b in zip(result, alone, strict=True):
            assert a[i].tobytes() == b[0].tobytes(), i
    p, o = batch(cells[::-1])
    rev = _core.kmeans_cells(p, o, SEEDS[::-1].copy(), MAX_K, 3, 100)
    for a, b in zip(result, rev, strict=True):
        assert a.tobytes() == b[::-1].tobytes()


def test_seed_changes_only_that_cell(cells):
    rng = np.random.default_rng(5)
    noisy = [rng.normal(0, 1, (60, 2)) for _ in range(3)]
    p, o = batch(noisy)
    a = _core.kmeans_cells(p, o, np.array([1, 2, 3], np.uint64), 4, 1, 100)
    b = _core.kmeans_cells(p, o, np.array([1, 99, 3], np.uint64), 4, 1, 100)
    for x, y in zip(a, b, strict=True):
        assert x[0].tobytes() == y[0].tobytes()
        assert x[2].tobytes() == y[2].tobytes()


def test_defaults_and_empty_batch():
    p, o = batch([np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])])
    wss, centers, counts, _, _ = _core.kmeans_cells(p, o, np.array([0], np.uint64), 2)
    assert wss.shape == (1, 2) and counts[0, 1].sum() == 3
    wss, centers, counts, mean_norm, _ = _core.kmeans_cells(
        np.empty((0, 2)), np.zeros(1, np.int64), np.empty(0, np.uint64), 3
    )
    assert wss.shape == (0, 3) and centers.shape == (0, 3, 3, 2) and counts.shape == (0, 3, 3)
    assert mean_norm.shape == (0, 3, 3)


def test_more_restarts_never_worse():
    rng = np.random.default_rng(9)
    pts = [rng.normal(0, 1, (80, 2)) for _ in range(5)]
    p, o = batch(pts)
    seeds = np.arange(5, dtype=np.uint64)
    one = _core.kmeans_cells(p, o, seeds, 4, 1, 100)[0]
    many = _core.kmeans_cells(p, o, seeds, 4, 10, 100)[0]
    # For K = 2 both start the cell's generator stream alike, so the first restart of `many`
    # is the only restart of `one` (for K >= 3 the streams differ).
    assert np.all(many[:, :2] <= one[:, :2] + 1e-12)


POINTS = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])


@pytest.mark.parametrize(
    ("offsets", "seeds"),
    [
        ([1, 4], [0]),  # does not start at 0
        ([0, 3, 2, 4], [0, 0, 0]),  # decreases
        ([0, 3], [0]),  # does not end at len(points)
        ([0, 5], [0]),  # past the end
        ([0, -1, 4], [0, 0]),  # negative
        ([0, 2, 4], [0]),  # one entry too many for the seeds
        ([0, 4], [0, 1]),  # one entry too few for the seeds
        ([], []),  # empty offsets
    ],
)
def test_bad_offsets(offsets, seeds):
    with pytest.raises(ValueError, match="offsets"):
        _core.kmeans_cells(POINTS, np.asarray(offsets, np.int64), np.asarray(seeds, np.uint64), 2)


@pytest.mark.parametrize(
    "kwargs", [{"max_k": 0}, {"max_k": 2, "n_init": 0}, {"max_k": 2, "max_iter": 0}]
)
def test_zero_counts(kwargs):
    with pytest.raises(ValueError):
        _core.kmeans_cells(POINTS, np.array([0, 4], np.int64), np.array([0], np.uint64), **kwargs)


def test_bad_points_shape():
    with pytest.raises(ValueError, match="points"):
        _core.kmeans_cells(
            np.zeros((4, 3)), np.array([0, 4], np.int64), np.array([0], np.uint64), 2
        )


def _modes_by_numpy(points, centers, counts, mean_speed, median, eight):
    """One cell's modes written out in numpy, the reference for `_core.cell_modes`."""
    valid = counts > 0
    c, n_, s = centers[valid], counts[valid], mean_speed[valid]
    d2 = np.sum((points[:, None, :] - c[None]) ** 2, axis=2)
    label = np.argmin(d2, axis=1)  # the first centre on a tie
    direction = np.arctan2(points[:, 1], points[:, 0])
    angle = np.arctan2(c[:, 1], c[:, 0])
    angle = np.where(angle <= -np.pi, angle + 2 * np.pi, angle)
    weight = n_ / n_.sum()
    if median:
        for m in range(angle.size):
            a = direction[label == m]
            if a.size:
                cost = np.array([np.abs(wrap_angle(ai - a)).sum() for ai in a])
                angle[m] = a[np.flatnonzero(cost <= cost.min() + 1e-9)[0]]  # ties: the first
    if eight:
        sector = np.mod(np.round(angle / (np.pi / 4)).astype(int), 8)
        groups = np.unique(sector)
        cnt = np.array([n_[sector == g].sum() for g in groups])
        spd = np.array([(s * n_)[sector == g].sum() for g in groups]) / cnt
        wgt = np.array([weight[sector == g].sum() for g in groups])
        order = np.argsort(-cnt, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        label = rank[np.searchsorted(groups, sector[label])]
        angle = wrap_angle(groups[order] * np.pi / 4)
        n_, s, weight = cnt[order], spd[order], wgt[order]
    speed = np.hypot(points[:, 0], points[:, 1])
    members = np.bincount(label, minlength=angle.size)
    resultant = np.array(
        [
            np.mean(np.cos(direction[label == m] - angle[m])) if members[m] else 0.0
            for m in range(angle.size)
        ]
    )
    std = np.array(
        [
            max(np.std(speed[label == m], ddof=1) if members[m] > 1 else 0.3, 0.05)
            for m in range(angle.size)
        ]
    )
    return angle, s, weight, n_, members, resultant, std


@pytest.mark.parametrize(
    ("median", "eight"), [(False, False), (True, False), (False, True), (True, True)]
)
def test_cell_modes_match_a_numpy_reference(median, eight):
    rng = np.random.default_rng(5)
    k = 4
    sizes = rng.integers(1, 40, size=30)
    offsets = np.concatenate(([0], np.cumsum(sizes)))
    points = rng.normal(size=(sizes.sum(), 2))
    centers = rng.normal(size=(30, k, 2))
    counts = np.sort(rng.integers(0, 9, size=(30, k)), axis=1)[:, ::-1].copy()
    counts[:, 0] += 1  # every cell has a cluster
    centers[3, 1] = centers[3, 0]  # equal centres: the first wins
    mean_speed = rng.uniform(0.3, 2.0, size=(30, k))
    got = _core.cell_modes(points, offsets, centers, counts, mean_speed, median=median, eight=eight)
    n = got[0]
    for c in range(30):
        p = points[offsets[c] : offsets[c + 1]]
        want = _modes_by_numpy(p, centers[c], counts[c], mean_speed[c], median, eight)
        assert n[c] == want[0].size
        for layer, expected in zip(got[1:], want, strict=True):
            np.testing.assert_allclose(layer[c, : n[c]], expected, rtol=1e-12, atol=1e-12)
            pad = layer[c, n[c] :]
            assert np.all(pad == 0) if pad.dtype.kind == "i" else np.all(np.isnan(pad))
    with pytest.raises(ValueError):  # a cell without a cluster
        _core.cell_modes(points, offsets, centers, np.zeros_like(counts), mean_speed)
