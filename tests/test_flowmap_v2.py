"""Flow map format 2: per-mode spreads, the coverage layer, log_density, format 1 loading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from crowdmap import CrowdMapper, FlowMap, Grid, InputError
from crowdmap.flowmap import (
    DEFAULT_KAPPA,
    DEFAULT_SPEED_STD,
    FORMAT_VERSION,
    KAPPA_MAX,
    kappa_from_resultant,
)


def synthetic(n: int, kappa: float, speed: float, speed_std: float, direction: float, seed: int):
    """n movements in the unit cell [0, 1)^2 with von Mises directions and normal speeds."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, 1.0, (n, 2))
    theta = np.angle(np.exp(1j * rng.vonmises(direction, kappa, n)))
    return np.column_stack((xy, np.abs(rng.normal(speed, speed_std, n)), theta))


@pytest.mark.parametrize(("kappa", "speed_std"), [(2.0, 0.1), (8.0, 0.2), (30.0, 0.3)])
def test_spreads_match_the_generating_distribution(kappa: float, speed_std: float):
    obs = synthetic(3000, kappa, 1.5, speed_std, 0.7, seed=1)
    mapper = CrowdMapper(max_clusters=1, max_samples_per_cell=3000, min_speed=0.0)
    fm = mapper.fit(obs).flow_map()
    assert fm.mode_angle[0, 0, 0] == pytest.approx(0.7, abs=0.05)
    assert fm.mode_kappa[0, 0, 0] == pytest.approx(kappa, rel=0.12)
    assert fm.mode_speed_std[0, 0, 0] == pytest.approx(speed_std, rel=0.08)


def test_two_opposite_flows_get_their_own_spreads():
    a = synthetic(1500, 20.0, 1.0, 0.1, 0.0, seed=2)
    b = synthetic(500, 5.0, 1.4, 0.3, np.pi, seed=3)
    fm = CrowdMapper(max_samples_per_cell=2000, min_speed=0.0).fit(np.vstack((a, b))).flow_map()
    assert fm.n_modes[0, 0] == 2
    assert fm.mode_kappa[0, 0, :2] == pytest.approx([20.0, 5.0], rel=0.2)
    assert fm.mode_speed_std[0, 0, :2] == pytest.approx([0.1, 0.3], rel=0.15)


def test_kappa_from_resultant():
    from scipy.special import i0, i1

    for k in (0.5, 1.0, 3.0, 10.0, 50.0):
        assert kappa_from_resultant(i1(k) / i0(k)) == pytest.approx(k, rel=0.02)
    assert kappa_from_resultant(1.0) == KAPPA_MAX
    assert kappa_from_resultant(0.0) == 0.0
    assert kappa_from_resultant(0.99, n=1) == 0.0  # one sample: no information


def test_eight_direction_maps_have_spreads():
    obs = synthetic(1000, 8.0, 1.2, 0.2, 0.1, seed=4)
    fm = CrowdMapper(directions="8", min_speed=0.0, max_samples_per_cell=1000).fit(obs).flow_map()
    assert fm.mode_angle[0, 0, 0] == 0.0
    assert 5.0 < fm.mode_kappa[0, 0, 0] < 9.0  # measured about the snapped direction


def test_spreads_do_not_depend_on_chunking():
    obs = synthetic(800, 4.0, 1.0, 0.3, 1.0, seed=5)
    whole = CrowdMapper(seed=3).fit(obs).flow_map()
    mapper = CrowdMapper(seed=3)
    for part in np.array_split(obs, 7):
        mapper.partial_fit(part)
        mapper.flow_map()
    chunked = mapper.flow_map()
    np.testing.assert_array_equal(whole.mode_kappa, chunked.mode_kappa)
    np.testing.assert_array_equal(whole.mode_speed_std, chunked.mode_speed_std)


# ---------------------------------------------------------------- coverage


def test_watch_adds_seconds_to_cells_whose_centres_are_in_the_disk():
    mapper = CrowdMapper(extent=(0, 0, 10, 6))
    mapper.partial_fit([[5.2, 3.1, 1.0, 0.0]])
    assert np.all(np.isnan(mapper.flow_map().coverage))  # never told: unknown
    mapper.watch((5.0, 3.0), 1.0, 0.1).watch((5.0, 3.0), 1.0, 0.1)
    cov = mapper.flow_map().coverage
    centres = mapper.grid.cell_centers().reshape(6, 10, 2)
    inside = np.hypot(centres[..., 0] - 5.0, centres[..., 1] - 3.0) <= 1.0
    np.testing.assert_allclose(cov, np.where(inside, 0.2, 0.0))
    assert inside.sum() == 4
    mapper.watch((100.0, 100.0), 2.0, 5.0)  # off the grid: nothing changes
    np.testing.assert_allclose(mapper.flow_map().coverage, cov)


def test_watch_cells_and_hull():
    mapper = CrowdMapper(extent=(0, 0, 4, 4))
    mapper.partial_fit([[1.5, 1.5, 1.0, 0.0]])
    mask = np.zeros((4, 4), bool)
    mask[0, :] = True
    mapper.watch_cells(mask, 3.0)
    mapper.watch_hull([[0.0, 0.0], [3.9, 0.0], [0.0, 3.9]], 10.0)  # lower-left triangle
    cov = mapper.flow_map().coverage
    assert cov[0, 0] == 13.0 and cov[0, 3] == 3.0 and cov[3, 3] == 0.0 and cov[1, 1] == 10.0
    # sparse mappers grow their grid to the watched cells
    sparse = CrowdMapper().fit([[0.5, 0.5, 1.0, 0.0]]).watch((0.5, 0.5), 3.0, 1.0)
    fm = sparse.flow_map()
    assert fm.grid.shape == (7, 7) and fm.coverage[3, 3] == 1.0 and fm.cell_count[3, 3] == 1


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda m: m.watch((0.0,), 1.0, 1.0), "center_xy"),
        (lambda m: m.watch((0.0, 0.0), -1.0, 1.0), "radius"),
        (lambda m: m.watch((0.0, 0.0), 1.0, np.nan), "seconds"),
        (lambda m: m.watch_cells(np.ones((2, 2), bool), 1.0), "mask"),
        (lambda m: m.watch_hull(np.zeros((3, 3)), 1.0), "points"),
    ],
)
def test_watch_bad_input(call, name: str):
    with pytest.raises(InputError, match=rf"^{name}:"):
        call(CrowdMapper(extent=(0, 0, 4, 4)))


# ---------------------------------------------------------------- files


def built_map() -> FlowMap:
    obs = np.vstack(
        [
            synthetic(300, 6.0, 1.2, 0.2, 0.0, seed=6),
            synthetic(100, 3.0, 0.8, 0.3, 2.0, seed=7) + np.array([1.0, 0.0, 0.0, 0.0]),
        ]
    )
    mapper = CrowdMapper(extent=(0, 0, 3, 2)).fit(obs)
    return mapper.watch((1.0, 1.0), 1.5, 60.0).flow_map()


def test_round_trip_of_format_2(tmp_path: Path):
    fm = built_map()
    assert FORMAT_VERSION == 2
    loaded = FlowMap.load(fm.save(tmp_path / "map.npz"))
    for name in ("mode_kappa", "mode_speed_std", "coverage", "mode_angle", "cell_count"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(fm, name), err_msg=name)


def test_format_1_loads_with_the_documented_defaults(tmp_path: Path):
    fm = built_map()
    path = fm.save(tmp_path / "v2.npz")
    with np.load(path) as npz:
        arrays = {
            k: npz[k] for k in npz.files if k not in ("mode_kappa", "mode_speed_std", "coverage")
        }
    arrays["format_version"] = np.int64(1)
    np.savez(tmp_path / "v1.npz", **arrays)
    old = FlowMap.load(tmp_path / "v1.npz")
    present = ~np.isnan(fm.mode_angle)
    np.testing.assert_array_equal(old.mode_kappa[present], DEFAULT_KAPPA)
    np.testing.assert_array_equal(old.mode_speed_std[present], DEFAULT_SPEED_STD)
    assert np.all(np.isnan(old.mode_kappa[~present]))
    assert np.all(np.isnan(old.coverage))
    assert DEFAULT_KAPPA == pytest.approx(4.5, abs=0.1)  # circular std 0.5 rad


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("coverage", None),
        ("mode_kappa", None),
        ("coverage", np.zeros((3, 3))),
        ("coverage", -np.ones((2, 3))),
        ("mode_kappa", -np.ones((2, 3, 4))),
        ("mode_speed_std", np.zeros((2, 3, 4))),
    ],
)
def test_bad_format_2_files_name_file_and_array(tmp_path: Path, name: str, value):
    path = built_map().save(tmp_path / "map.npz")
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    if value is None:
        del arrays[name]
    else:
        arrays[name] = value
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(InputError) as exc:
        FlowMap.load(bad)
    message = str(exc.value)
    assert message.startswith(str(bad)) and name in message and "\n" not in message


# ---------------------------------------------------------------- density


def integral(fm: FlowMap, xy: tuple[float, float], concentration: float = 0.0) -> float:
    """Midpoint rule over speed in [0, 6] m/s and a full turn of directions."""
    ns, na = 1200, 720
    speed = (np.arange(ns) + 0.5) * (6.0 / ns)
    angle = -np.pi + (np.arange(na) + 0.5) * (2 * np.pi / na)
    s, a = (g.ravel() for g in np.meshgrid(speed, angle))
    dens = np.exp(fm.log_density(np.tile(xy, (s.size, 1)), s, a, concentration))
    return float(dens.sum() * (6.0 / ns) * (2 * np.pi / na))


def test_density_integrates_to_one_in_every_cell_and_off_the_map():
    fm = built_map()
    assert np.any(fm.n_modes >= 2) or np.any(fm.n_modes == 1)
    rows, cols = fm.grid.shape
    centres = fm.grid.cell_centers().reshape(rows, cols, 2)
    for r in range(rows):
        for c in range(cols):
            assert integral(fm, tuple(centres[r, c])) == pytest.approx(1.0, abs=1e-3)
    assert integral(fm, (-50.0, 7.0)) == pytest.approx(1.0, abs=1e-3)  # the fallback
    for r in range(rows):  # the Dirichlet-process predictive too
        assert integral(fm, tuple(centres[r, 0]), 2.0) == pytest.approx(1.0, abs=1e-3)


def test_the_dirichlet_process_predictive_bounds_a_movement_against_the_flow():
    fm = built_map()
    xy = np.array([[0.5, 0.5], [0.5, 0.5]])  # the eastward cell
    rows, cols, _ = fm.grid.cell_of(xy[:1])
    n = int(np.sum(fm.mode_count[rows[0], cols[0]]))
    speed, angle = np.array([1.2, 1.2]), np.array([0.0, np.pi])  # with and against the flow
    plain = fm.log_density(xy, speed, angle)
    assert np.array_equal(plain, fm.log_density(xy, speed, angle, 0.0))
    alpha = 1.0
    dp = fm.log_density(xy, speed, angle, alpha)
    ref = fm.reference_log_density(speed)
    # (n p_c + alpha p_ref) / (n + alpha), by hand
    expect = np.log((n * np.exp(plain) + alpha * np.exp(ref)) / (n + alpha))
    np.testing.assert_allclose(dp, expect, rtol=1e-12)
    assert plain[1] < np.log(alpha / (n + alpha)) + ref[1] - 3  # the mixture alone: below
    assert dp[1] >= np.log(alpha / (n + alpha)) + ref[1]  # the predictive: bounded
    assert dp[0] == pytest.approx(plain[0], abs=0.1)  # with the flow, hardly changed
    off = fm.log_density([[-50.0, 7.0]], [1.2], [0.0], alpha)  # off the map: the fallback
    assert off == pytest.approx(fm.reference_log_density([1.2]))
    with pytest.raises(InputError, match="concentration: expected a number >= 0"):
        fm.log_density(xy, speed, angle, -1.0)


def test_density_of_a_sharp_slow_mode_still_integrates():
    # A mode whose normal would put mass below 0 m/s: truncation renormalises it.
    grid = Grid((0.0, 0.0), 1.0, (1, 1))
    one = np.ones((1, 1, 1))
    fm = FlowMap(
        grid,
        0.5 * one,
        0.2 * one,
        one,
        np.ones((1, 1, 1), np.int64),
        np.ones((1, 1), np.int64),
        mode_kappa=KAPPA_MAX * one,
        mode_speed_std=0.3 * one,
    )
    assert integral(fm, (0.5, 0.5)) == pytest.approx(1.0, abs=1e-3)


def test_density_prefers_the_mapped_flow():
    fm = built_map()
    ld = fm.log_density([[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]], [1.2, 1.2, 3.0], [0.0, np.pi, 0.0])
    assert ld[0] > ld[1] + 5 and ld[0] > ld[2] + 5


def test_density_bad_input():
    fm = built_map()
    with pytest.raises(InputError, match=r"^xy:"):
        fm.log_density(np.zeros((2, 3)), [1.0, 1.0], [0.0, 0.0])
    with pytest.raises(InputError, match=r"^xy, speed, angle:"):
        fm.log_density(np.zeros((2, 2)), [1.0], [0.0, 0.0])
    with pytest.raises(InputError, match=r"^angle:"):
        fm.log_density(np.zeros((1, 2)), [1.0], [np.nan])


def test_mapping_run_fills_coverage_around_the_patrol():
    from crowdmap.experiments.mapping import MappingConfig, run_mapping
    from crowdmap.sim.scene import load_scene

    cfg = MappingConfig(mapping_duration=20.0, testing_windows=0, eval_every=10.0)
    fm = run_mapping(load_scene("fountain"), 0, cfg).robot_map
    assert np.all(np.isfinite(fm.coverage))
    assert fm.coverage.max() > 0 and fm.coverage.max() <= 20.0 + 1e-6
    assert np.all(fm.coverage[fm.cell_count > 0] >= 0)


def test_recording_coverage_is_its_hull_for_its_duration():
    from crowdmap.datasets.synthetic import two_lane_corridor
    from crowdmap.mapper import watch_recording
    from crowdmap.observations import observations_from_tracks

    tracks = two_lane_corridor(seed=0)
    split = float(tracks.t.min()) + 0.5 * tracks.duration
    mapper = CrowdMapper().fit(observations_from_tracks(tracks, until=split))
    watch_recording(mapper, tracks, until=split)
    fm = mapper.flow_map()
    assert fm.coverage.max() == pytest.approx(split - float(tracks.t.min()))
    # cells on the hull's edge can hold starts while their centres lie outside it
    assert np.mean(fm.coverage[fm.cell_count > 0] > 0) > 0.7
