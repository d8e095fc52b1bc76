"""CrowdMapper: flow modes per cell, online updates, determinism and argument checks."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import crowdmap.mapper as mapper_module
import numpy as np
import pytest
from _maps import MAP_LAYERS
from crowdmap import CrowdMapper, FlowMap, InputError, observations_from_tracks
from crowdmap.datasets.synthetic import two_lane_corridor
from crowdmap.flowmap import DEFAULT_KAPPA, DEFAULT_SPEED_STD, KAPPA_MAX
from crowdmap.geometry import angle_difference, wrap_angle
from hypothesis import given, settings
from hypothesis import strategies as st

CORRIDOR_EXTENT = (0.0, 0.0, 20.0, 3.0)
INNER = slice(2, 18)  # columns away from the corridor's ends


@pytest.fixture(scope="module")
def corridor_obs() -> np.ndarray:
    return observations_from_tracks(two_lane_corridor())


@pytest.fixture(scope="module")
def corridor_map(corridor_obs) -> FlowMap:
    return CrowdMapper(extent=CORRIDOR_EXTENT, resolution=1).fit(corridor_obs).flow_map()


def cell_obs(n, theta, speed=1.2, cell=(0.0, 0.0), size=1.0, seed=0, dt=1.0) -> np.ndarray:
    """n observations starting uniformly in the square at `cell`, given headings (rad)."""
    rng = np.random.default_rng(seed)
    theta = np.broadcast_to(np.asarray(theta, dtype=float), (n,))
    speed = np.broadcast_to(np.asarray(speed, dtype=float), (n,))
    xy = np.asarray(cell) + rng.uniform(0.0, size, (n, 2)) * 0.999
    return np.column_stack((xy, speed * dt, wrap_angle(theta)))


def assert_maps_identical(a: FlowMap, b: FlowMap) -> None:
    assert a.grid == b.grid
    for name in ("mode_angle", "mode_speed", "mode_weight", "mode_count", "cell_count"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit for bit, NaN included
    assert a.meta == b.meta


# ---------------------------------------------------------------- the corridor


def test_corridor_southern_lane_flows_east(corridor_map):
    assert corridor_map.grid.shape == (3, 20)
    row = slice(0, 1)
    assert np.all(corridor_map.n_modes[row, INNER] == 1)
    east = corridor_map.mode_angle[0, INNER, 0]
    assert np.all(np.degrees(angle_difference(east, 0.0)) < 5.0), np.degrees(east)
    np.testing.assert_array_equal(corridor_map.mode_weight[0, INNER, 0], 1.0)
    np.testing.assert_allclose(corridor_map.mode_speed[0, INNER, 0], 1.2, atol=0.1)


def test_corridor_northern_lane_flows_west(corridor_map):
    assert np.all(corridor_map.n_modes[2, INNER] == 1)
    west = corridor_map.mode_angle[2, INNER, 0]
    assert np.all(np.degrees(angle_difference(west, np.pi)) < 5.0), np.degrees(west)
    np.testing.assert_array_equal(corridor_map.mode_weight[2, INNER, 0], 1.0)


def test_corridor_shared_strip_has_both_directions(corridor_map):
    assert np.all(corridor_map.n_modes[1, INNER] == 2)
    angles = corridor_map.mode_angle[1, INNER, :2]
    to_east = np.degrees(angle_difference(angles, 0.0))
    to_west = np.degrees(angle_difference(angles, np.pi))
    # One mode each way, in either order.
    assert np.all(np.sort(np.minimum(to_east, to_west), axis=1) < 5.0)
    assert np.all((to_east < 5.0).sum(axis=1) == 1) and np.all((to_west < 5.0).sum(axis=1) == 1)
    weights = corridor_map.mode_weight[1, INNER, :2]
    np.testing.assert_allclose(weights, 0.5, atol=0.15)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    assert np.all(weights[:, 0] >= weights[:, 1])  # heaviest first
    counts = corridor_map.mode_count[1, INNER, :2]
    assert np.all(counts[:, 0] >= counts[:, 1])


def test_corridor_counts_and_meta(corridor_obs, corridor_map):
    meta = corridor_map.meta
    assert meta["n_observations"] == corridor_obs.shape[0]
    params = meta["crowdmap_mapper"]
    assert params["extent"] == list(CORRIDOR_EXTENT) and params["resolution"] == 1.0
    assert params["selection"] == "mean" and params["max_clusters"] == 4
    inside = (
        (corridor_obs[:, 0] >= 0)
        & (corridor_obs[:, 0] < 20)
        & (corridor_obs[:, 1] >= 0)
        & (corridor_obs[:, 1] < 3)
    )
    # Outside counts everything off the extent; cell_count everything on it, slow or not.
    assert meta["n_outside"] == int(np.sum(~inside)) > 0
    assert corridor_map.cell_count.sum() == int(np.sum(inside))
    assert meta["n_slow"] == int(np.sum(corridor_obs[:, 2] < 0.2))
    # Modes cluster a sample of the cell; their counts never exceed the cell's count.
    assert np.all(corridor_map.mode_count.sum(axis=2) <= corridor_map.cell_count)


def test_paper_selection_gives_at_least_as_many_directions(corridor_obs, corridor_map):
    paper = CrowdMapper(extent=CORRIDOR_EXTENT, resolution=1, selection="paper")
    paper_map = paper.fit(corridor_obs).flow_map()
    busy = corridor_map.cell_count >= 30
    assert busy[:, INNER].all()
    assert np.all(paper_map.n_modes[busy] >= corridor_map.n_modes[busy])
    assert paper_map.n_modes[busy].mean() > corridor_map.n_modes[busy].mean()


def test_bic_selection_finds_the_corridor_lanes(corridor_obs):
    fm = CrowdMapper(extent=CORRIDOR_EXTENT, resolution=1, selection="bic").fit(corridor_obs)
    n = fm.flow_map().n_modes
    assert np.all(n[0, INNER] >= 1) and np.all(n[1, INNER] >= 2)


def test_q_selection_keeps_a_second_direction_only_when_it_pays_on_held_out_q():
    rng = np.random.default_rng(3)
    noise = lambda n: rng.normal(0.0, 0.1, n)  # noqa: E731
    # two equal opposite flows: one direction scores q ~ 0.5, two ~ 1 / 1.5
    even = cell_obs(60, np.where(np.arange(60) % 2 == 0, 0.0, np.pi) + noise(60), seed=1)
    # 90 % one way: one direction scores ~0.9, two still ~ 1 / 1.5
    skewed = cell_obs(60, np.where(np.arange(60) % 10 == 0, np.pi, 0.0) + noise(60), seed=2)
    skewed[:, 0] += 1.0  # the next cell
    obs = np.vstack((even, skewed))
    by_q = CrowdMapper(extent=(0, 0, 2, 1), selection="q").fit(obs).flow_map()
    assert by_q.n_modes.tolist() == [[2, 1]]
    assert angle_difference(by_q.mode_angle[0, 1, 0], 0.0) < 0.1
    # the elbow rule keeps both directions of the skewed cell
    assert CrowdMapper(extent=(0, 0, 2, 1)).fit(obs).flow_map().n_modes.tolist() == [[2, 2]]
    # same map however the observations arrive
    chunked = CrowdMapper(extent=(0, 0, 2, 1), selection="q")
    for chunk in np.array_split(obs[rng.permutation(len(obs))], 5):
        chunked.partial_fit(chunk)
    whole = CrowdMapper(extent=(0, 0, 2, 1), selection="q").fit(obs[np.argsort(obs[:, 0])])
    assert chunked.flow_map().n_modes.tolist() == whole.flow_map().n_modes.tolist()


def test_borrowing_fills_empty_cells_from_their_busiest_neighbour():
    from crowdmap.mapper import borrow_from_neighbours

    obs = np.vstack(
        (
            cell_obs(30, 0.0, cell=(1, 1), seed=1),  # busy, east
            cell_obs(10, np.pi / 2, cell=(3, 1), seed=2),  # quieter, north
            cell_obs(2, np.pi, cell=(2, 1), seed=3),  # too few for modes of its own
        )
    )
    plain = CrowdMapper(extent=(0, 0, 6, 3)).fit(obs).flow_map()
    mapper = CrowdMapper(extent=(0, 0, 6, 3), borrow_neighbours=True)
    smoothed = mapper.fit(obs).flow_map()
    assert plain.n_modes[1].tolist() == [0, 1, 0, 1, 0, 0]
    # (1, 2) sits between both and takes the busier cell's flow; its count stays its own
    assert smoothed.n_modes[1].tolist() == [1, 1, 1, 1, 1, 0]
    np.testing.assert_allclose(smoothed.mode_angle[1, [0, 2], 0], plain.mode_angle[1, 1, 0])
    np.testing.assert_allclose(smoothed.mode_angle[1, 4, 0], plain.mode_angle[1, 3, 0])
    np.testing.assert_array_equal(smoothed.cell_count, plain.cell_count)
    assert smoothed.n_modes[:, 5].tolist() == [0, 0, 0]  # no neighbour with modes
    assert smoothed.meta["crowdmap_mapper"]["borrow_neighbours"] is True
    # the same smoothing on any map
    again = borrow_from_neighbours(plain)
    for name in MAP_LAYERS:
        np.testing.assert_array_equal(getattr(again, name), getattr(smoothed, name), err_msg=name)
    with pytest.raises(InputError, match=r"^borrow_neighbours:"):
        CrowdMapper(borrow_neighbours="yes")  # type: ignore[arg-type]


# ---------------------------------------------------------------- directions


def two_flows(deg: float, n: int = 100, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    theta = np.radians(np.where(np.arange(n) % 2 == 0, deg, -deg)) + rng.normal(0, 0.01, n)
    return cell_obs(n, theta, speed=rng.normal(1.2, 0.02, n), seed=seed)


def test_eight_directions_snap_and_merge():
    obs = two_flows(15.0)
    params = {"extent": (0, 0, 1, 1), "wss_threshold": 0.05}
    # K-means separates the two flows at +-15 deg ...
    cont = CrowdMapper(**params).fit(obs).flow_map()
    assert cont.n_modes[0, 0] == 2
    np.testing.assert_allclose(np.sort(np.degrees(cont.mode_angle[0, 0, :2])), [-15, 15], atol=1)
    # ... both snap to 0 and merge into one mode carrying everything.
    snapped = CrowdMapper(directions="8", **params).fit(obs).flow_map()
    assert snapped.n_modes[0, 0] == 1
    assert snapped.mode_angle[0, 0, 0] == 0.0
    assert snapped.mode_weight[0, 0, 0] == pytest.approx(1.0)
    assert snapped.mode_count[0, 0, 0] == 100
    expected_speed = np.sum(cont.mode_speed[0, 0, :2] * cont.mode_count[0, 0, :2]) / 100
    assert snapped.mode_speed[0, 0, 0] == pytest.approx(expected_speed)


def test_eight_directions_are_multiples_of_pi_over_4(corridor_obs):
    rng = np.random.default_rng(4)
    obs = np.column_stack(
        (rng.uniform(0, 4, (800, 2)), rng.uniform(0.3, 2.0, 800), rng.uniform(-np.pi, np.pi, 800))
    )
    for data in (obs, corridor_obs):
        fm = CrowdMapper(directions="8", wss_threshold=0.1).fit(data).flow_map()
        a = fm.mode_angle[~np.isnan(fm.mode_angle)]
        assert a.size > 0
        k = a / (np.pi / 4)
        np.testing.assert_allclose(k, np.round(k), atol=1e-12)
        assert np.all((a > -np.pi) & (a <= np.pi))
        # No duplicates within a cell.
        for cell in fm.mode_angle.reshape(-1, fm.max_modes):
            present = cell[~np.isnan(cell)]
            assert np.unique(present).size == present.size
        w = np.nansum(fm.mode_weight, axis=2)
        np.testing.assert_allclose(w[fm.n_modes > 0], 1.0)


def test_eight_directions_west_is_pi():
    obs = cell_obs(40, np.radians(np.linspace(170, 190, 40)))
    fm = CrowdMapper(extent=(0, 0, 1, 1), directions="8").fit(obs).flow_map()
    assert fm.n_modes[0, 0] == 1 and fm.mode_angle[0, 0, 0] == np.pi


def test_flow_across_pi_is_one_mode():
    rng = np.random.default_rng(1)
    theta = np.radians(rng.uniform(175.0, 185.0, 200))  # straddles +-pi once wrapped
    obs = cell_obs(200, theta, speed=rng.normal(1.2, 0.05, 200))
    assert np.any(obs[:, 3] < 0) and np.any(obs[:, 3] > 0)
    fm = CrowdMapper(extent=(0, 0, 1, 1)).fit(obs).flow_map()
    assert fm.n_modes[0, 0] == 1
    assert np.degrees(angle_difference(fm.mode_angle[0, 0, 0], np.pi)) < 2.0
    assert fm.mode_weight[0, 0, 0] == 1.0 and fm.mode_count[0, 0, 0] == 200


# ---------------------------------------------------------------- counting and filtering


def test_min_observations():
    obs = np.concatenate((cell_obs(2, 0.0, cell=(0, 0)), cell_obs(3, 0.0, cell=(1, 0))))
    fm = CrowdMapper(extent=(0, 0, 2, 1), min_observations=3).fit(obs).flow_map()
    np.testing.assert_array_equal(fm.cell_count, [[2, 3]])
    np.testing.assert_array_equal(fm.n_modes, [[0, 1]])
    assert np.all(np.isnan(fm.mode_angle[0, 0])) and np.all(fm.mode_count[0, 0] == 0)
    fm = CrowdMapper(extent=(0, 0, 2, 1), min_observations=2).fit(obs).flow_map()
    np.testing.assert_array_equal(fm.n_modes, [[1, 1]])
    fm = CrowdMapper(extent=(0, 0, 2, 1), min_observations=4).fit(obs).flow_map()
    np.testing.assert_array_equal(fm.n_modes, [[0, 0]])
    np.testing.assert_array_equal(fm.cell_count, [[2, 3]])


def test_extent_counts_outside_observations():
    inside = cell_obs(10, 0.0, cell=(1, 1))
    outside = np.array(
        [
            [-0.01, 1.5, 1.0, 0.0],
            [3.0, 1.5, 1.0, 0.0],  # x_max is exclusive
            [1.5, 3.0, 1.0, 0.0],
            [1.5, -5.0, 1.0, 0.0],
            [100.0, 100.0, 1.0, 0.0],
        ]
    )
    m = CrowdMapper(extent=(0, 0, 3, 3), min_observations=1)
    fm = m.fit(np.concatenate((inside, outside))).flow_map()
    assert m.n_outside_ == 5 and fm.meta["n_outside"] == 5
    assert m.n_observations_ == 15 and fm.meta["n_observations"] == 15
    assert fm.grid.shape == (3, 3) and fm.grid.origin == (0.0, 0.0)
    assert fm.cell_count.sum() == 10 and fm.cell_count[1, 1] == 10
    # Accumulates across partial_fit; fit resets.
    m.partial_fit(outside)
    assert m.n_outside_ == 10 and m.flow_map().meta["n_outside"] == 10
    m.fit(inside)
    assert m.n_outside_ == 0 and m.n_observations_ == 10


def test_extent_not_a_multiple_of_resolution_still_counts_outside():
    # The docstring: "the map covers exactly this rectangle and observations starting outside
    # it are counted in n_outside_". With extent x_max = 2.5 and 1 m cells the grid reaches
    # x = 3; an observation starting at x = 2.7 lies outside the extent all the same.
    m = CrowdMapper(extent=(0, 0, 2.5, 1), resolution=1, min_observations=1)
    fm = m.fit(np.array([[2.7, 0.5, 1.0, 0.0], [1.5, 0.5, 1.0, 0.0]])).flow_map()
    assert fm.meta["crowdmap_mapper"]["extent"] == [0.0, 0.0, 2.5, 1.0]
    assert m.n_outside_ == 1, (m.n_outside_, fm.grid.extent)
    assert fm.cell_count.sum() == 1


def test_only_outside_observations_cannot_be_mapped():
    m = CrowdMapper(extent=(0, 0, 3, 3))
    m.fit(np.array([[10.0, 10.0, 1.0, 0.0]]))
    with pytest.raises(InputError, match="outside"):
        m.flow_map()
    with pytest.raises(InputError):
        CrowdMapper().flow_map()


def test_min_speed_counts_slow_observations():
    fast = cell_obs(10, 0.0, speed=1.0)
    slow = cell_obs(30, np.pi, speed=0.1, seed=1)  # many slow ones walking west
    standing = cell_obs(5, 0.0, speed=0.0, seed=2)
    m = CrowdMapper(extent=(0, 0, 1, 1))
    fm = m.fit(np.concatenate((fast, slow, standing))).flow_map()
    assert m.n_slow_ == 35 and fm.meta["n_slow"] == 35
    assert m.n_outside_ == 0
    # Slow observations are not clustered: one east mode from the 10 fast ones.
    assert fm.n_modes[0, 0] == 1 and fm.mode_count[0, 0, 0] == 10
    assert abs(fm.mode_angle[0, 0, 0]) < 1e-9
    # The threshold is on l / dt: 1 m windows are 1 m/s at dt = 1 s but 0.5 m/s at dt = 2 s.
    both = np.concatenate((fast, slow))
    assert CrowdMapper(min_speed=0.6, dt=1.0).fit(both).n_slow_ == 30
    assert CrowdMapper(min_speed=0.6, dt=2.0).fit(both).n_slow_ == 40
    assert CrowdMapper(min_speed=0.4, dt=2.0).fit(both).n_slow_ == 30
    # min_speed = 0 keeps everything, standing people included.
    m0 = CrowdMapper(extent=(0, 0, 1, 1), min_speed=0.0)
    fm0 = m0.fit(np.concatenate((fast, slow, standing))).flow_map()
    assert m0.n_slow_ == 0 and fm0.cell_count[0, 0] == 45
    assert fm0.mode_count[0, 0].sum() == 45


def test_all_slow_gives_walkable_cells_without_modes():
    m = CrowdMapper().fit(cell_obs(5, 0.0, speed=0.05))
    fm = m.flow_map()
    assert fm.cell_count.sum() == 5 and fm.meta["n_slow"] == 5
    assert np.all(fm.n_modes == 0)


def test_no_extent_covers_everything_fed():
    rng = np.random.default_rng(7)
    n = 600
    obs = np.column_stack(
        (
            rng.uniform(-7.3, 4.1, n),
            rng.uniform(-12.6, -3.2, n),
            rng.uniform(0.5, 1.5, n),
            rng.uniform(-np.pi, np.pi, n),
        )
    )
    m = CrowdMapper(resolution=0.5)
    fm = m.fit(obs).flow_map()
    assert m.n_outside_ == 0 and m.n_slow_ == 0
    assert fm.meta["crowdmap_mapper"]["extent"] is None
    assert fm.grid.resolution == 0.5
    x0, y0, x1, y1 = fm.grid.extent
    assert x0 <= obs[:, 0].min() and obs[:, 0].max() < x1
    assert y0 <= obs[:, 1].min() and obs[:, 1].max() < y1
    # The grid is the smallest one: no empty border row or column.
    assert fm.cell_count[0].sum() > 0 and fm.cell_count[-1].sum() > 0
    assert fm.cell_count[:, 0].sum() > 0 and fm.cell_count[:, -1].sum() > 0
    # Anchored at the world origin.
    ratio = np.asarray(fm.grid.origin) / 0.5
    np.testing.assert_allclose(ratio, np.round(ratio), atol=1e-9)
    # Every observation is in the map, in the cell the map's own grid says.
    rows, cols, inside = fm.grid.cell_of(obs[:, :2])
    assert inside.all()
    hist = np.zeros(fm.grid.shape, dtype=np.int64)
    np.add.at(hist, (rows, cols), 1)
    np.testing.assert_array_equal(hist, fm.cell_count)


def test_no_extent_covers_points_on_cell_boundaries():
    # Centimetre-rounded positions on 0.1 m cells: x = 0.3 lies on a cell boundary. The
    # mapper bins it with floor(0.3 / 0.1) = 2 (0.3 / 0.1 == 2.9999999999999996), but the
    # map's grid (origin -0.2) puts it at floor((0.3 + 0.2) / 0.1) = 5 = past the last column:
    # the observation is fed but not on the returned map.
    obs = np.array([[-0.15, 0.05, 1.0, 0.0]] * 3 + [[0.3, 0.05, 1.0, 0.0]] * 3)
    fm = CrowdMapper(resolution=0.1, min_observations=1).fit(obs).flow_map()
    rows, cols, inside = fm.grid.cell_of(obs[:, :2])
    assert inside.all(), (fm.grid, obs[~inside])
    hist = np.zeros(fm.grid.shape, dtype=np.int64)
    np.add.at(hist, (rows, cols), 1)
    np.testing.assert_array_equal(hist, fm.cell_count)
    angle, _ = fm.modes_at(obs[:, :2])
    assert np.all(angle[:, 0] == 0.0)


def test_max_samples_per_cell_bounds_the_sample():
    obs = np.concatenate((cell_obs(600, 0.0), cell_obs(400, np.pi / 2, seed=1)))
    m = CrowdMapper(extent=(0, 0, 1, 1), max_samples_per_cell=50, wss_threshold=0.1)
    fm = m.fit(obs).flow_map()
    assert fm.cell_count[0, 0] == 1000
    assert fm.mode_count[0, 0].sum() == 50
    assert fm.n_modes[0, 0] == 2
    assert 0.4 <= fm.mode_weight[0, 0, 0] <= 0.8  # about 0.6: a uniform sample
    # Chunked feeding keeps the same sample.
    m2 = CrowdMapper(extent=(0, 0, 1, 1), max_samples_per_cell=50, wss_threshold=0.1)
    for chunk in np.array_split(obs, 7):
        m2.partial_fit(chunk)
    assert_maps_identical(fm, m2.flow_map())


# ---------------------------------------------------------------- online updates


class _StoreSpy:
    """A mapper's cell store that records how many cells each `recluster` clustered."""

    def __init__(self, store, calls: list[int]) -> None:
        self._store, self._calls = store, calls

    def recluster(self, *args):
        clustered = self._store.recluster(*args)
        if clustered:  # a call with nothing to cluster is kmeans_cells not called
            self._calls.append(clustered)
        return clustered

    def __len__(self) -> int:
        return len(self._store)

    def __getattr__(self, name):
        return getattr(self._store, name)


def spy_on_clustering(monkeypatch, mapper: CrowdMapper, fused: bool) -> list[int]:
    """Record how many cells each clustering call of `mapper` clusters: the Rust core's
    one-pass `recluster` (`fused`) or `kmeans_cells` after the samples are taken out."""
    calls: list[int] = []
    if fused:
        mapper._store = _StoreSpy(mapper._store, calls)
        return calls
    real = mapper_module._core.kmeans_cells

    def spy(points, offsets, *args, **kwargs):
        calls.append(len(offsets) - 1)
        return real(points, offsets, *args, **kwargs)

    public = {name: getattr(mapper_module._core, name) for name in mapper_module._core.__all__}
    core = SimpleNamespace(**{**public, "kmeans_cells": spy})
    monkeypatch.setattr(mapper_module, "_core", core)
    mapper._cluster_dirty = mapper._cluster_taken  # type: ignore[method-assign]
    return calls


@pytest.mark.parametrize("fused", [True, False], ids=["recluster", "samples taken out"])
def test_flow_map_reclusters_only_dirty_cells(monkeypatch, fused):
    chunk_a = np.concatenate(
        (
            cell_obs(20, 0.0, cell=(0, 0)),
            cell_obs(20, np.pi / 2, cell=(1, 0), seed=1),
            cell_obs(20, np.pi, cell=(1, 1), seed=2),
            cell_obs(2, np.pi, cell=(0, 1), seed=3),  # too few for modes
        )
    )
    chunk_b = cell_obs(20, -np.pi / 2, cell=(1, 0), seed=4)  # only cell (row 0, col 1)
    m = CrowdMapper(extent=(0, 0, 2, 2))
    calls = spy_on_clustering(monkeypatch, m, fused)
    first = m.partial_fit(chunk_a).flow_map()
    assert calls == [3]
    assert first.n_modes[0, 1] == 1 and first.n_modes[0, 0] == 1

    second = m.partial_fit(chunk_b).flow_map()
    assert calls == [3, 1]
    touched = (0, 1)
    assert second.n_modes[touched] == 2
    assert second.cell_count[touched] == 40
    np.testing.assert_allclose(
        np.sort(second.mode_angle[0, 1, :2]), [-np.pi / 2, np.pi / 2], atol=0.01
    )
    for name in ("mode_angle", "mode_speed", "mode_weight", "mode_count"):
        a, b = getattr(first, name).copy(), getattr(second, name).copy()
        a[touched], b[touched] = 0, 0
        assert a.tobytes() == b.tobytes(), name
    assert not np.array_equal(first.mode_angle[touched], second.mode_angle[touched], equal_nan=True)

    # Nothing new: nothing re-clustered. Only slow or outside observations: likewise, but a
    # standing person still counts in its cell.
    third = m.flow_map()
    extra = np.array([[0.5, 0.5, 0.0, 0.0], [-1.0, 0.5, 1.0, 0.0]])
    m.partial_fit(extra)
    fourth = m.flow_map()
    assert calls == [3, 1]
    assert_maps_equal_but_meta(second, third)
    assert fourth.cell_count[0, 0] == second.cell_count[0, 0] + 1
    for name in ("mode_angle", "mode_speed", "mode_weight", "mode_count"):
        assert getattr(second, name).tobytes() == getattr(fourth, name).tobytes(), name

    # The online result equals a batch fit of everything.
    everything = np.concatenate((chunk_a, chunk_b, extra))
    batch = CrowdMapper(extent=(0, 0, 2, 2)).fit(everything).flow_map()
    assert_maps_identical(fourth, batch)


def assert_maps_equal_but_meta(a: FlowMap, b: FlowMap) -> None:
    assert_maps_identical(
        FlowMap(a.grid, a.mode_angle, a.mode_speed, a.mode_weight, a.mode_count, a.cell_count),
        FlowMap(b.grid, b.mode_angle, b.mode_speed, b.mode_weight, b.mode_count, b.cell_count),
    )


def test_same_seed_identical_maps(corridor_obs):
    params = {"resolution": 0.7, "max_samples_per_cell": 40, "seed": 12345}
    a = CrowdMapper(**params).fit(corridor_obs).flow_map()
    b = CrowdMapper(**params).fit(corridor_obs).flow_map()
    assert_maps_identical(a, b)
    # Refitting the same mapper gives the same map too.
    m = CrowdMapper(**params)
    m.fit(corridor_obs[::-1])
    assert_maps_identical(a, m.fit(corridor_obs).flow_map())


def test_sources_recorded_in_meta():
    m = CrowdMapper(extent=(0, 0, 1, 1))
    m.partial_fit(cell_obs(5, 0.0), source="a.txt")
    m.partial_fit(cell_obs(5, 0.0, seed=1), source="b.txt")
    m.partial_fit(cell_obs(5, 0.0, seed=2), source="a.txt")
    m.partial_fit(cell_obs(5, 0.0, seed=3))
    assert m.sources_ == ["a.txt", "b.txt"]
    assert m.flow_map().meta["sources"] == ["a.txt", "b.txt"]


# ---------------------------------------------------------------- properties

obs_rows = st.tuples(
    st.floats(0.0, 2.999, allow_nan=False),
    st.floats(0.0, 2.999, allow_nan=False),
    st.floats(0.0, 3.0, allow_nan=False),
    st.floats(-math.pi, math.pi, allow_nan=False),
)
observations = st.lists(obs_rows, min_size=0, max_size=80).map(
    lambda rows: np.array(rows, dtype=float).reshape(-1, 4)
)
mapper_params = st.fixed_dictionaries(
    {
        "max_clusters": st.integers(1, 4),
        "selection": st.sampled_from(["mean", "paper", "bic"]),
        "directions": st.sampled_from(["continuous", "8"]),
        "min_observations": st.integers(1, 5),
        "wss_threshold": st.sampled_from([0.01, 0.5, 2.0]),
        "min_speed": st.sampled_from([0.0, 0.2]),
        "max_samples_per_cell": st.integers(5, 40),
        "seed": st.integers(0, 2**32),
        "extent": st.sampled_from([(0.0, 0.0, 3.0, 3.0), (0.5, 0.5, 2.5, 2.5), None]),
    }
)


def fit_or_none(params: dict, obs: np.ndarray) -> FlowMap | None:
    m = CrowdMapper(**params).fit(obs)
    try:
        return m.flow_map()
    except InputError:
        assert m.n_outside_ == obs.shape[0]
        return None


@settings(max_examples=100, deadline=None)
@given(obs=observations, params=mapper_params)
def test_map_invariants(obs, params):
    fm = fit_or_none(params, obs)
    if fm is None:
        return
    k = params["max_clusters"]
    assert fm.max_modes == k
    n = fm.n_modes
    assert np.all(n <= k)
    present = ~np.isnan(fm.mode_angle)
    # Modes fill the first slots; absent slots are NaN / 0.
    assert np.all(present[..., 1:] <= present[..., :-1])
    assert np.array_equal(present, ~np.isnan(fm.mode_weight))
    assert np.array_equal(present, ~np.isnan(fm.mode_speed))
    assert np.all(fm.mode_count[present] > 0) and np.all(fm.mode_count[~present] == 0)
    a = fm.mode_angle[present]
    assert np.all((a > -np.pi) & (a <= np.pi))
    assert np.all(fm.mode_speed[present] >= 0)
    w = np.nansum(fm.mode_weight, axis=2)
    np.testing.assert_allclose(w[n > 0], 1.0, rtol=0, atol=1e-12)
    assert np.all(fm.mode_weight[present] > 0)
    # Heaviest first.
    counts = fm.mode_count
    assert np.all(counts[..., 1:] <= counts[..., :-1])
    # Mode counts add up to the clustered sample: at most the cell's count and the cap.
    total = counts.sum(axis=2)
    assert np.all(total <= fm.cell_count)
    assert np.all(total <= params["max_samples_per_cell"])
    # ... and exactly the cell's fast observations up to the cap (slow ones only count).
    fast = obs[obs[:, 2] >= params["min_speed"]]
    rows, cols, inside = fm.grid.cell_of(fast[:, :2])
    n_fast = np.zeros(fm.grid.shape, dtype=np.int64)
    np.add.at(n_fast, (rows[inside], cols[inside]), 1)
    has = n > 0
    np.testing.assert_array_equal(
        total[has], np.minimum(n_fast[has], params["max_samples_per_cell"])
    )
    assert np.all(fm.cell_count[has] >= params["min_observations"])
    if params["directions"] == "8":
        q = a / (np.pi / 4)
        np.testing.assert_allclose(q, np.round(q), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    obs=observations,
    params=mapper_params,
    cuts=st.lists(st.integers(0, 80), max_size=5),
    peek=st.lists(st.booleans(), min_size=6, max_size=6),
)
def test_partial_fit_in_chunks_equals_batch(obs, params, cuts, peek):
    batch = fit_or_none(params, obs)
    m = CrowdMapper(**params)
    bounds = sorted({0, obs.shape[0], *(min(c, obs.shape[0]) for c in cuts)})
    for i, (lo, hi) in enumerate(itertools.pairwise(bounds)):
        m.partial_fit(obs[lo:hi])
        if peek[i]:  # an intermediate map must not change the final one
            try:
                m.flow_map()
            except InputError:
                pass
    if batch is None:
        with pytest.raises(InputError):
            m.flow_map()
        return
    assert_maps_identical(batch, m.flow_map())


# ---------------------------------------------------------------- argument checks


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"resolution": 0.0}, "resolution"),
        ({"resolution": -1.0}, "resolution"),
        ({"resolution": float("nan")}, "resolution"),
        ({"extent": (0, 0, 0, 1)}, "extent"),
        ({"extent": (0, 2, 1, 1)}, "extent"),
        ({"max_clusters": 0}, "max_clusters"),
        ({"max_clusters": 2.5}, "max_clusters"),
        ({"max_clusters": True}, "max_clusters"),
        ({"selection": "elbow"}, "selection"),
        ({"wss_threshold": 0.0}, "wss_threshold"),
        ({"wss_threshold": -0.5}, "wss_threshold"),
        ({"min_wss_drop": 1.0}, "min_wss_drop"),
        ({"min_wss_drop": -0.1}, "min_wss_drop"),
        ({"min_wss_drop": float("nan")}, "min_wss_drop"),
        ({"directions": "4"}, "directions"),
        ({"min_observations": 0}, "min_observations"),
        ({"min_speed": -0.1}, "min_speed"),
        ({"min_speed": float("nan")}, "min_speed"),
        ({"min_speed": float("inf")}, "min_speed"),
        ({"max_samples_per_cell": 0}, "max_samples_per_cell"),
        ({"max_samples_per_cell": 3, "max_clusters": 4}, "max_samples_per_cell"),
        ({"max_samples_per_cell": 4, "min_observations": 5}, "max_samples_per_cell"),
        ({"n_init": 0}, "n_init"),
        ({"max_iter": 0}, "max_iter"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -1.0}, "dt"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"resolution": "a"}, "resolution"),
        ({"dt": None}, "dt"),
        ({"min_speed": "a"}, "min_speed"),
        ({"min_speed": None}, "min_speed"),
        ({"min_wss_drop": "x"}, "min_wss_drop"),
        ({"half_life": "soon"}, "half_life"),
        ({"extent": (0, 0, 1)}, "extent"),
    ],
)
def test_bad_parameters_are_named(kwargs, name):
    with pytest.raises(InputError, match=rf"^{name}:"):
        CrowdMapper(**kwargs)


def test_seed_beyond_64_bits_is_rejected_up_front():
    # Seeds up to 2**64 - 1 work; a larger one is accepted by the constructor but then
    # crashes partial_fit with OverflowError. It should be an InputError naming `seed`.
    obs = cell_obs(5, 0.0)
    CrowdMapper(seed=2**64 - 1).fit(obs).flow_map()
    with pytest.raises(InputError, match=r"^seed:"):
        CrowdMapper(seed=2**64).fit(obs)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((3, 3)),
        np.zeros((3, 5)),
        np.zeros(4),
        np.array([[0.5, 0.5, np.nan, 0.0]]),
        np.array([[0.5, np.inf, 1.0, 0.0]]),
        np.array([[0.5, 0.5, -0.1, 0.0]]),
        [["a", "b", "c", "d"]],
    ],
    ids=["3-cols", "5-cols", "1-d", "nan", "inf", "negative-l", "strings"],
)
def test_bad_observations_are_named(bad):
    m = CrowdMapper()
    with pytest.raises(InputError, match=r"^observations:"):
        m.partial_fit(bad)
    with pytest.raises(InputError, match=r"^observations:"):
        m.fit(bad)
    assert m.n_observations_ == 0


@pytest.mark.parametrize("x", [1e7, 1e19, 1e300])
def test_one_far_off_position_is_refused_by_the_map_size_naming_the_span(x):
    """A corrupt coordinate makes a map too large to build: refused in one line that
    points at the data, not a panic in the core or an integer overflow."""
    obs = np.vstack((cell_obs(20, 0.0), [[x, 0.5, 1.0, 0.0]]))
    mapper = CrowdMapper().partial_fit(obs)
    with pytest.raises(
        InputError, match=r"^resolution .*the observations span .* error in the data"
    ):
        mapper.flow_map()


@pytest.mark.parametrize("half_life", [None, 600.0])
def test_times_of_the_wrong_length_are_named(half_life):
    obs = cell_obs(5, 0.0)
    m = CrowdMapper(half_life=half_life)
    with pytest.raises(InputError, match=r"^time: expected one time per observation"):
        m.partial_fit(obs, time=np.arange(3.0))
    assert m.n_observations_ == 0
    m.partial_fit(obs, time=7.0)  # one time for all
    assert m.n_observations_ == 5


# ---------------------------------------------------------------- the elbow rules


@pytest.mark.parametrize(
    ("wss", "n", "selection", "expected"),
    [
        ([1.0, 0.5, 0.2, 0.1], 10, "mean", 1),  # K = 1 already below 0.5 per observation
        ([20.0, 2.0, 1.0, 0.5], 10, "mean", 2),  # 0.2 < 0.5 and a marked drop
        ([20.0, 18.0, 1.0, 0.5], 10, "mean", 1),  # K = 2 does not drop by 30%: keep 1
        ([20.0, 10.0, 4.0, 1.0], 10, "mean", 3),  # 0.4 < 0.5 at K = 3
        ([20.0, 10.0, 8.0, 1.0], 10, "mean", 2),  # K = 3 drops only 20%: keep 2
        ([100.0, 50.0, 25.0, 12.0], 10, "mean", 4),  # never below: max_k
        ([20.0, 10.0, np.nan, np.nan], 2, "mean", 2),  # K > n unavailable
        ([20.0, np.nan, np.nan, np.nan], 1, "mean", 1),
        ([20.0, 2.0, 1.0, 0.5], 10, "paper", 4),  # absolute WSS 0.5 is not below 0.5
        ([20.0, 2.0, 1.0, 0.4], 10, "paper", 4),
        ([20.0, 2.0, 0.3, 0.2], 10, "paper", 3),
        ([0.4, 0.1, 0.05, 0.0], 10, "paper", 1),
    ],
)
def test_select_k_hand_computed(wss, n, selection, expected):
    chosen = mapper_module.select_k(np.array([wss]), np.array([n]), selection, 0.5, 0.3)
    assert chosen.dtype == np.int64
    assert chosen.tolist() == [expected]


def test_select_k_bic_prefers_separated_clusters():
    # Two tight clusters far apart: K = 2 wins; one tight cluster: K = 1.
    wss = np.array([[400.0, 0.5, 0.499, 0.498], [0.5, 0.499, 0.498, 0.497]])
    chosen = mapper_module.select_k(wss, np.array([100, 100]), "bic")
    assert chosen.tolist() == [2, 1]


def test_forgetting_fades_old_flows_and_does_not_depend_on_chunks():
    rng = np.random.default_rng(5)

    def stream(angle: float, n: int) -> np.ndarray:
        return np.column_stack(
            (rng.uniform(0, 2, (n, 2)), rng.normal(1.2, 0.05, n), rng.normal(angle, 0.1, n))
        )

    east, west = stream(0.0, 400), stream(np.pi, 40)  # a quiet cell's later, fewer walkers
    t_east, t_west = np.linspace(0, 100, 400), np.linspace(7200, 7300, 40)
    obs, times = np.vstack((east, west)), np.concatenate((t_east, t_west))

    def directions(mapper: CrowdMapper) -> set[int]:
        fm = mapper.flow_map()
        a = fm.mode_angle[~np.isnan(fm.mode_angle)]
        return {round(abs(float(x)) / np.pi) for x in a}  # 0: east, 1: west

    assert directions(CrowdMapper(seed=0).fit(obs)) == {0, 1}  # everything, equally
    forgetful = CrowdMapper(seed=0, half_life=600.0).fit(obs, time=times)
    assert directions(forgetful) == {1}  # two hours later, twelve half-lives: east is gone
    chunked = CrowdMapper(seed=0, half_life=600.0)
    for part in np.array_split(np.arange(len(obs)), 7):
        chunked.partial_fit(obs[part], time=times[part])
    a, b = forgetful.flow_map(), chunked.flow_map()
    np.testing.assert_array_equal(a.mode_angle, b.mode_angle)
    assert forgetful.flow_map().meta["crowdmap_mapper"]["half_life"] == 600.0
    with pytest.raises(InputError, match="time: a mapper with half_life needs"):
        CrowdMapper(half_life=600.0).partial_fit(obs)
    with pytest.raises(InputError, match="half_life: expected a time > 0 s"):
        CrowdMapper(half_life=0.0)


def test_a_map_too_big_for_memory_is_refused_before_it_is_built():
    with pytest.raises(InputError, match=r"resolution \(--resolution\): 0.001 m cells make"):
        CrowdMapper(resolution=0.001, extent=(0, 0, 100, 100))
    rng = np.random.default_rng(0)
    spread = np.column_stack((rng.uniform(0, 50, (200, 2)), np.ones(200), np.zeros(200)))
    mapper = CrowdMapper(resolution=0.001).partial_fit(spread)  # sparse: cheap so far
    with pytest.raises(InputError, match="above the 2 GB limit"):
        mapper.flow_map()
    with pytest.raises(InputError, match="above the 2 GB limit"):
        mapper.watch_hull(spread[:, :2], 1.0)


def test_median_mode_direction_is_the_members_circular_median():
    rng = np.random.default_rng(3)
    # one cell: most walk due east, a few at +60 degrees pull the mean up, not the median
    angles = np.concatenate((rng.normal(0.0, 0.02, 40), np.full(12, np.pi / 3)))
    obs = np.column_stack((np.full((52, 2), 0.5), np.full(52, 1.2), angles))
    kw = {"max_clusters": 1, "seed": 0}
    mean = CrowdMapper(**kw).fit(obs).flow_map().mode_angle[0, 0, 0]
    median = CrowdMapper(mode_direction="median", **kw).fit(obs).flow_map().mode_angle[0, 0, 0]
    assert mean > 0.15 and abs(median) < 0.05
    with pytest.raises(InputError, match="mode_direction: expected one of mean, median"):
        CrowdMapper(mode_direction="mode")


@pytest.mark.parametrize("half_life", [None, 600.0])  # the one-pass and the numpy path
def test_median_of_movements_due_west_is_pi_and_the_map_loads(tmp_path, half_life):
    """Headings of -pi give velocities (-l, -0.0), whose atan2 is -pi: the median must
    still be given in (-pi, pi], or FlowMap.load refuses the saved map."""
    obs = np.column_stack((np.full((5, 2), 0.5), np.full(5, 1.0), np.full(5, -np.pi)))
    mapper = CrowdMapper(mode_direction="median", half_life=half_life)
    fm = mapper.fit(obs, time=np.zeros(5)).flow_map()
    assert fm.mode_angle[0, 0, 0] == np.pi
    fm.save(tmp_path / "west.npz")
    assert FlowMap.load(tmp_path / "west.npz").mode_angle[0, 0, 0] == np.pi


@pytest.mark.parametrize(("n", "cap"), [(50, 1000), (2000, 100)])  # quiet and busy cells
def test_forgetting_weighs_an_observation_one_half_life_old_by_half(n: int, cap: int):
    shares = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        old = np.column_stack((np.full((n, 2), 0.5), np.full(n, 1.2), rng.normal(0, 0.05, n)))
        new = old.copy()
        new[:, 3] = rng.normal(np.pi, 0.05, n)
        mapper = CrowdMapper(seed=seed, half_life=600.0, max_samples_per_cell=cap)
        mapper.fit(np.vstack((old, new)), time=np.r_[np.zeros(n), np.full(n, 600.0)])
        fm = mapper.flow_map()
        east = np.abs(np.nan_to_num(fm.mode_angle[0, 0], nan=np.pi)) < 1
        shares.append(float(np.sum(fm.mode_weight[0, 0][east])))
    # weights 1/2 : 1, so the old flow holds a third of the map's weight, not a fifth
    assert np.mean(shares) == pytest.approx(1 / 3, abs=0.06)


# ---------------------------------------------------------------- the per-cell store


def clustered_obs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Movements [x, y, l, theta] crowding a few 1 m cells (beyond a small sample cap)
    and scattered elsewhere, some slow, with out-of-order times (s)."""
    rng = np.random.default_rng(seed)
    centre = rng.choice(np.array([[0.5, 0.5], [2.5, 1.5], [-1.5, 3.5]]), size=n)
    scattered = rng.uniform(-3.0, 5.0, (n, 2))
    xy = np.where(rng.random((n, 1)) < 0.7, centre + rng.normal(0, 0.2, (n, 2)), scattered)
    length = np.where(rng.random(n) < 0.1, 0.05, rng.gamma(4.0, 0.3, n))
    theta = rng.choice([0.3, 2.0, -2.5], size=n) + rng.normal(0, 0.3, n)
    time = rng.uniform(0.0, 600.0, n)
    return np.column_stack((xy, length, theta)), time


@pytest.mark.parametrize("half_life", [None, 120.0])
@pytest.mark.parametrize("sparse", [False, True])
def test_maps_are_the_same_however_the_feed_is_chunked(half_life, sparse):
    obs, time = clustered_obs(3000, seed=11)
    where = {"origin": (-0.25, 0.25)} if sparse else {"extent": (-2.0, -1.0, 4.0, 4.0)}
    kwargs = dict(max_samples_per_cell=16, half_life=half_life, directions="8", **where)
    whole = CrowdMapper(**kwargs).partial_fit(obs, time=time).flow_map()
    for bounds in ([0, 1, 2, 700, 701, 3000], [0, 999, 2000, 3000]):
        mapper = CrowdMapper(**kwargs)
        maps = []
        for lo, hi in itertools.pairwise(bounds):
            maps.append(mapper.partial_fit(obs[lo:hi], time=time[lo:hi]).flow_map())
        snapshot = {name: getattr(maps[0], name).copy() for name in MAP_LAYERS}
        assert maps[-1].grid == whole.grid
        for name in MAP_LAYERS:
            np.testing.assert_array_equal(getattr(maps[-1], name), getattr(whole, name))
            # a map handed out earlier does not change when the mapper is fed more
            np.testing.assert_array_equal(getattr(maps[0], name), snapshot[name])
        # what the mapper skips checking, the FlowMap constructor accepts unchanged
        again = FlowMap(maps[-1].grid, *(getattr(maps[-1], n) for n in MAP_LAYERS[:5]))
        np.testing.assert_array_equal(again.mode_angle, maps[-1].mode_angle)


def test_a_map_without_copies_is_a_read_only_view_the_mapper_updates():
    obs, _ = clustered_obs(3000, seed=12)
    extent = (-2.0, -1.0, 4.0, 4.0)
    mapper = CrowdMapper(extent=extent, max_samples_per_cell=16)
    live = mapper.partial_fit(obs[:1500]).flow_map(copy=False)
    kept = mapper.flow_map()  # a copy, the same
    for name in MAP_LAYERS:
        np.testing.assert_array_equal(getattr(live, name), getattr(kept, name))
        assert not getattr(live, name).flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        live.mode_angle[0, 0, 0] = 1.0
    after = mapper.partial_fit(obs[1500:]).flow_map()
    for name in MAP_LAYERS:  # the view followed the mapper; the copy did not
        np.testing.assert_array_equal(getattr(live, name), getattr(after, name))
    assert not np.array_equal(kept.cell_count, after.cell_count)
    whole = CrowdMapper(extent=extent, max_samples_per_cell=16).partial_fit(obs).flow_map()
    np.testing.assert_array_equal(live.mode_angle, whole.mode_angle)


def _splitmix64(x: int) -> int:
    mask = 2**64 - 1
    z = (x + 0x9E3779B97F4A7C15) & mask
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    return z ^ (z >> 31)


@pytest.mark.parametrize("half_life", [None, 60.0])
def test_cell_samples_are_the_bottom_k_of_a_slow_reference(half_life):
    cap, seed, res = 5, 3, 1.0
    obs, time = clustered_obs(400, seed=2)
    obs[:40, 2] = 0.0  # slow: counted, never sampled
    mapper = CrowdMapper(resolution=res, max_samples_per_cell=cap, seed=seed, half_life=half_life)
    for lo, hi in itertools.pairwise([0, 3, 150, 151, 400]):
        mapper.partial_fit(obs[lo:hi], time=time[lo:hi])

    # The reference: per cell, every non-slow movement in arrival order, then a stable sort
    # by key, the `cap` first kept (priorities as the mapper documents them).
    cells: dict[tuple[int, int], list[tuple[float, int, int]]] = {}
    counts: dict[tuple[int, int], int] = {}
    salt = _splitmix64(seed)
    for i, (x, y, length, _) in enumerate(obs):
        key = (math.floor(y / res + 1e-9), math.floor(x / res + 1e-9))
        counts[key] = counts.get(key, 0) + 1
        if length < mapper.min_speed:
            continue
        priority = _splitmix64(i ^ salt)
        if half_life is None:
            order_key = priority
        else:
            u = (float(priority) + 0.5) / 2.0**64
            order_key = math.log(-math.log(u)) - time[i] * (math.log(2.0) / half_life)
        cells.setdefault(key, []).append((order_key, i, priority))
    want = {key: sorted(entries, key=lambda e: e[0])[:cap] for key, entries in cells.items()}

    keys, offsets, velocity, priority, when = mapper._store.take_dirty()
    assert {tuple(k) for k in keys.tolist()} == set(counts)
    for c, key in enumerate(map(tuple, keys.tolist())):
        got = priority[offsets[c] : offsets[c + 1]].tolist()
        assert got == [p for _, _, p in want.get(key, [])], key
        arrivals = [i for _, i, _ in want.get(key, [])]
        np.testing.assert_array_equal(when[offsets[c] : offsets[c + 1]], time[arrivals])
        speed = obs[arrivals, 2]
        np.testing.assert_allclose(
            velocity[offsets[c] : offsets[c + 1]],
            np.column_stack((speed * np.cos(obs[arrivals, 3]), speed * np.sin(obs[arrivals, 3]))),
        )
    count_keys, count = mapper._store.take_counts()
    assert dict(zip(map(tuple, count_keys.tolist()), count.tolist(), strict=True)) == counts
    assert mapper._store.take_dirty()[0].shape == (0, 2)  # flags cleared


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"selection": "paper"},
        {"selection": "bic"},
        {"mode_direction": "median"},
        {"directions": "8"},
        {"min_observations": 10, "max_clusters": 3},
        {"borrow_neighbours": True},
        {"extent": (-5.0, -5.0, 40.0, 15.0)},
    ],
    ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "defaults",
)
def test_the_one_pass_recluster_is_the_samples_taken_out(settings):
    """The Rust core's `recluster` and the path that takes the samples out to numpy give
    the same map, bit for bit, but for the concentrations (their powers are libm's in
    one and numpy's in the other), over a first map and an update of it that moves into
    new cells (a grid that grows, without an extent)."""
    rng = np.random.default_rng(1)
    n = 20_000
    obs = np.column_stack(
        (
            rng.uniform(0, 20, n),
            rng.uniform(0, 10, n),
            rng.uniform(0, 2, n),
            rng.uniform(-np.pi, np.pi, n),
        )
    )
    obs[16_000:, 0] += 15.0  # the update also reaches cells east of the first map
    maps = []
    for fused in (True, False):
        m = CrowdMapper(resolution=0.5, **settings)
        if not fused:
            m._cluster_dirty = m._cluster_taken  # type: ignore[method-assign]
        m.fit(obs[:12_000]).flow_map(copy=False)
        maps.append(m.partial_fit(obs[12_000:]).flow_map())
    one_pass, taken = maps
    for name in ("mode_angle", "mode_speed", "mode_weight", "mode_count", "mode_speed_std"):
        assert np.array_equal(getattr(one_pass, name), getattr(taken, name), equal_nan=True), name
    assert np.array_equal(np.isnan(one_pass.mode_kappa), np.isnan(taken.mode_kappa))
    np.testing.assert_allclose(one_pass.mode_kappa, taken.mode_kappa, rtol=1e-12)
    assert one_pass.n_modes.max() >= 2


@pytest.mark.parametrize("fused", [True, False], ids=["recluster", "samples-taken-out"])
def test_a_mode_of_one_movement_gets_the_default_spread_not_the_largest(fused):
    """One direction's resultant length is 1 whatever the flow's spread: a mode with a
    single member gets the default concentration and speed std, as a mode with none
    does, while a mode of several close directions keeps its measured concentration."""
    east = [[0.5, 0.5, 1.0, a] for a in (-0.1, 0.0, 0.05, 0.1)]
    obs = np.array([*east, [0.5, 0.5, 1.5, np.pi]])
    m = CrowdMapper(resolution=1.0, seed=0)
    if not fused:
        m._cluster_dirty = m._cluster_taken  # type: ignore[method-assign]
    fm = m.fit(obs).flow_map()
    assert fm.mode_count[0, 0, :2].tolist() == [4, 1]
    assert fm.mode_kappa[0, 0, 1] == DEFAULT_KAPPA
    assert fm.mode_speed_std[0, 0, 1] == DEFAULT_SPEED_STD
    assert 2 * DEFAULT_KAPPA < fm.mode_kappa[0, 0, 0] < KAPPA_MAX


def test_recluster_refuses_a_dirty_cell_off_the_layers_and_keeps_it():
    m = CrowdMapper(resolution=1.0).partial_fit(np.array([[5.5, 2.5, 1.0, 0.0]] * 5))
    small = mapper_module._Layers.empty((2, 2), m.max_clusters, 0, 0)
    args = (small.angle, small.speed, small.weight, small.count, small.kappa, small.speed_std)
    settings = (0, 0, 0, 3, 100, "mean", 0.5, 0.3, 3, False, False, 0.3, 0.05, 1.0)
    with pytest.raises(ValueError, match=r"cell \(2, 5\) lies outside the layers' 2 x 2"):
        m._store.recluster(*args, *settings)  # row0, col0, seed, n_init, ...
    assert m.flow_map().n_modes[0, 0] == 1  # the cell was not taken: it is still mapped
