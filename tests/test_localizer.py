"""The Localizer protocol, its factory, and the drive loop's bookkeeping."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from crowdmap import InputError
from crowdmap.geometry import world_to_robot, wrap_angle
from crowdmap.localization.localizer import (
    DeadReckoning,
    FilterConfig,
    Fusion,
    ParticleLocalizer,
    make_localizer,
    odometry_increment,
)
from crowdmap.observations import robot_to_world_observations, world_to_robot_observations


def path(n: int = 40) -> np.ndarray:
    """A curving path, (n, 3) poses, 0.1 m apart."""
    heading = wrap_angle(0.3 + 0.04 * np.arange(n))
    step = 0.1 * np.column_stack((np.cos(heading), np.sin(heading)))
    xy = np.array([2.0, 1.0]) + np.cumsum(step, axis=0)
    return np.column_stack((xy, heading))


def test_dead_reckoning_integrates_the_increments_back_to_the_poses():
    poses = path()
    odom_frame = poses + np.array([5.0, -3.0, 0.0])  # a shifted odometry frame
    loc = DeadReckoning(poses[0])
    for k in range(1, len(poses)):
        est = loc.step(odometry_increment(odom_frame[k - 1], odom_frame[k]))
    assert np.allclose(est.pose, poses[-1], atol=1e-9)
    assert np.all(np.isnan(est.covariance))


class Recorder:
    """A flow model that records what it is asked to score (robot frame) and is neutral."""

    def __init__(self) -> None:
        self.calls: list[np.ndarray] = []

    def log_likelihood(self, poses: np.ndarray, observations: np.ndarray) -> np.ndarray:
        self.calls.append(np.array(observations))
        return np.zeros(len(poses))

    def effective_count(self, observations: np.ndarray) -> float:
        return float(len(observations))


def test_every_movement_since_the_last_update_reaches_the_next_one_in_the_right_frame():
    poses = path(30)
    recorder = Recorder()
    config = FilterConfig(n_particles=20, alpha=(0.0,) * 4, init_std=(0.0, 0.0, 0.0))
    loc = ParticleLocalizer(poses[0], config, flow=recorder)  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    given = []
    for k in range(1, len(poses)):
        world = np.column_stack(
            (poses[k, :2] + rng.uniform(-3, 3, (2, 2)), np.ones(2), rng.uniform(-3, 3, 2))
        )
        given.append(world)
        loc.step(
            odometry_increment(poses[k - 1], poses[k]),
            movements=world_to_robot_observations(world, poses[k]),
        )
    # updates every 0.25 m: every third 0.1 m step
    assert len(recorder.calls) == 9 and loc.filter.n_updates == 9
    scored = np.concatenate(
        [robot_to_world_observations(c, poses[3 * (i + 1)]) for i, c in enumerate(recorder.calls)]
    )
    assert np.allclose(scored, np.concatenate(given[:27]), atol=1e-9)


def test_the_estimate_follows_the_odometry_between_updates():
    poses = path(5)
    config = FilterConfig(n_particles=50, alpha=(0.0,) * 4, init_std=(0.0, 0.0, 0.0))
    loc = ParticleLocalizer(poses[0], config, flow=Recorder())  # type: ignore[arg-type]
    for k in range(1, 3):  # 0.2 m: no motion update yet
        est = loc.step(odometry_increment(poses[k - 1], poses[k]))
    assert loc.filter.n_updates == 0
    assert np.allclose(est.pose, poses[2], atol=1e-9)
    assert est.effective_sample_size == pytest.approx(50)


def test_a_standing_robot_updates_only_when_asked():
    config = FilterConfig(n_particles=20, alpha=(0.0,) * 4, init_std=(0.1, 0.1, 0.0))
    recorder = Recorder()
    loc = ParticleLocalizer(np.zeros(3), config, flow=recorder)  # type: ignore[arg-type]
    seen = np.array([[1.0, 0.0, 1.0, 0.0]])
    for _ in range(5):  # standing still: movements are kept, no update
        loc.step(np.zeros(3), movements=seen)
    assert loc.filter.n_updates == 0
    loc.request_update()
    loc.step(np.zeros(3), movements=seen)
    assert loc.filter.n_updates == 1 and len(recorder.calls[0]) == 6
    loc.step(np.zeros(3), movements=seen)  # a request serves one step
    assert loc.filter.n_updates == 1
    DeadReckoning(np.zeros(3)).request_update()  # nothing to update, no error


def test_the_factory_builds_every_method_and_names_what_is_missing():
    start = np.zeros(3)
    assert isinstance(make_localizer("odometry", start), DeadReckoning)
    with pytest.raises(InputError, match="'amcl' needs a lidar model"):
        make_localizer("amcl", start)
    with pytest.raises(InputError, match="'fused' needs a flow model"):
        make_localizer("fused", start, lidar=object())  # type: ignore[arg-type]
    with pytest.raises(InputError, match="localizer: expected one of"):
        make_localizer("slam", start)
    crowd = make_localizer("crowd", start, flow=Recorder())  # type: ignore[arg-type]
    assert isinstance(crowd, ParticleLocalizer) and crowd.lidar is None


def test_bad_readings_and_settings_name_the_field():
    loc = make_localizer("crowd", np.zeros(3), flow=Recorder())  # type: ignore[arg-type]
    with pytest.raises(InputError, match="odometry: expected finite"):
        loc.step([np.nan, 0.0, 0.0])
    with pytest.raises(InputError, match=r"odometry: expected \(x, y, theta\)"):
        loc.step([0.1, 0.0])
    with pytest.raises(InputError, match="movements: expected shape"):
        loc.step([0.1, 0.0, 0.0], movements=np.zeros((2, 3)))
    with pytest.raises(InputError, match="init_std"):
        FilterConfig(init_std=(0.1, -1.0, 0.0))
    with pytest.raises(InputError, match="max_buffer"):
        FilterConfig(max_buffer=0)
    with pytest.raises(InputError, match=r"Fusion\.min_ess"):
        Fusion(min_ess=1.5)


def test_increments_are_in_the_frame_of_the_previous_pose():
    a = np.array([1.0, 2.0, np.pi / 2])
    b = np.array([1.0, 3.0, np.pi / 2 + 0.1])
    assert np.allclose(odometry_increment(a, b), [1.0, 0.0, 0.1])
    assert np.allclose(world_to_robot(b[None, :2], a)[0], odometry_increment(a, b)[:2])


def test_tempering_keeps_the_effective_sample_size_and_leaves_a_flat_model_alone():
    rng = np.random.default_rng(1)
    log_w = rng.normal(0, 0.3, 1000)
    fusion = Fusion(min_ess=0.5)
    sharp = -0.5 * (rng.normal(0, 1, 1000) / 0.05) ** 2
    lam = fusion.temper(log_w, sharp)
    assert 0 < lam < 1
    w = np.exp(log_w + lam * sharp - (log_w + lam * sharp).max())
    w0 = np.exp(log_w - log_w.max())
    ess, ess0 = w.sum() ** 2 / (w * w).sum(), w0.sum() ** 2 / (w0 * w0).sum()
    assert ess == pytest.approx(0.5 * ess0, rel=1e-3)
    assert fusion.temper(log_w, 0.01 * rng.normal(size=1000)) == 1.0
    assert Fusion(min_ess=0.0).temper(log_w, sharp) == 1.0


def test_a_long_stop_keeps_the_newest_movements_and_counts_the_others():
    recorder = Recorder()
    config = FilterConfig(n_particles=10, max_buffer=5)
    loc = ParticleLocalizer(np.zeros(3), config, flow=recorder)  # type: ignore[arg-type]
    for k in range(4):  # standing still: no update, movements pile up
        loc.step(np.zeros(3), movements=np.full((3, 4), float(k)))
    assert loc.n_dropped_movements == 7 and recorder.calls == []
    loc.step([0.3, 0.0, 0.0])  # moved enough: the update scores the five newest
    assert len(recorder.calls) == 1 and len(recorder.calls[0]) == 5


def test_a_movement_with_negative_length_is_refused_at_the_step_that_brings_it():
    recorder = Recorder()
    loc = ParticleLocalizer(np.zeros(3), FilterConfig(n_particles=10), flow=recorder)  # type: ignore[arg-type]
    loc.step(np.zeros(3), movements=[[1.0, 0.0, 1.0, 0.0]])
    with pytest.raises(InputError, match=r"^movements: column l"):
        loc.step([0.01, 0.0, 0.0], movements=[[0.0, 0.0, -1.0, 0.0]])
    loc.step([0.3, 0.0, 0.0])  # the good movement was kept, and the odometry not moved
    assert len(recorder.calls) == 1 and len(recorder.calls[0]) == 1


def test_the_flow_term_steers_a_wide_cloud_fully_and_a_tight_one_hardly():
    fusion = Fusion()
    wide = np.diag([0.5, 0.5, 0.1])
    tight = np.diag([0.03**2, 0.03**2, 0.001])
    assert fusion.cell_weight(wide, 1.0) == 1.0
    assert fusion.cell_weight(tight, 1.0) == pytest.approx(12 * 0.03**2)
    assert Fusion(cell_gate=False).cell_weight(tight, 1.0) == 1.0
    with pytest.raises(InputError, match=r"Fusion\.cell_gate"):
        Fusion(cell_gate="yes")  # type: ignore[arg-type]


class SharpFlow:
    """A flow model that pins x to 0 within 1 cm, on a map of 1 m cells."""

    flow_map = SimpleNamespace(grid=SimpleNamespace(resolution=1.0))

    def log_likelihood(self, poses: np.ndarray, observations: np.ndarray) -> np.ndarray:
        return -0.5 * (poses[:, 0] / 0.01) ** 2

    def effective_count(self, observations: np.ndarray) -> float:
        return float(len(observations))


class BlindLidar:
    """A lidar model that finds no usable beam in any scan."""

    def usable_beams(self, scan: np.ndarray, people: object) -> np.ndarray:
        return np.zeros(len(scan), dtype=bool)

    def log_likelihood(self, *args: object) -> np.ndarray:
        raise AssertionError("a scan without usable beams is not scored")


def test_the_fused_filter_tempers_the_crowd_when_the_scan_has_nothing_to_say():
    config = FilterConfig(n_particles=500, init_std=(0.5, 0.5, 0.1))
    fused = ParticleLocalizer(
        np.zeros(3),
        config,
        lidar=BlindLidar(),
        flow=SharpFlow(),
        seed=0,  # type: ignore[arg-type]
    )
    fused.step([0.3, 0.0, 0.0], scan=np.full(8, 10.0), movements=np.ones((5, 4)))
    (lam,) = fused.last_tempering
    assert 0 < lam < 1  # alone, the flow term would keep a handful of particles
    assert fused.filter.effective_sample_size == pytest.approx(0.5 * 500, rel=0.01)
    crowd = ParticleLocalizer(np.zeros(3), config, flow=SharpFlow(), seed=0)  # type: ignore[arg-type]
    crowd.step([0.3, 0.0, 0.0], movements=np.ones((5, 4)))
    assert crowd.last_tempering == () and crowd.filter.effective_sample_size < 20
