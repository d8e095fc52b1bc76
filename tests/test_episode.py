"""Simulated episodes: determinism, density, placement, sensors in the engine, run files."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from crowdmap import InputError
from crowdmap.sim.episode import CrowdEpisode
from crowdmap.sim.run import RunFile, RunRecorder
from crowdmap.sim.scene import load_scene, parse_scene

WALL_SCENE = """
name: wall-test
bounds: [0, 0, 12, 6]
walls:
  - [[8, 0], [8, 6]]
pedestrians:
  - name: stander
    count: 1
    speed: {mean: 0.5, std: 0.0, min: 0.5, max: 0.5}
    route:
      loop: [[5, 3], [5, 3.01]]
      width: 0
robot:
  starts: [[3, 3, 0]]
"""


def run(scene, seed: int, steps: int, velocity=(0.4, 0.0)):
    episode = CrowdEpisode(scene)
    first = episode.reset(seed=seed)
    out = [first]
    for _ in range(steps):
        out.append(episode.step(velocity))
    return episode, out


def test_same_seed_same_episode_bit_for_bit():
    scene = load_scene("conference")
    _, a = run(scene, seed=3, steps=60)
    _, b = run(scene, seed=3, steps=60)
    _, c = run(scene, seed=4, steps=60)
    for (oa, ta), (ob, tb) in zip(a, b, strict=True):
        assert ta.xy.tobytes() == tb.xy.tobytes()
        assert ta.robot_pose.tobytes() == tb.robot_pose.tobytes()
        assert oa.track_xy.tobytes() == ob.track_xy.tobytes()
        assert oa.lidar.tobytes() == ob.lidar.tobytes()
        assert oa.odometry.tobytes() == ob.odometry.tobytes()
    assert a[-1][1].xy.tobytes() != c[-1][1].xy.tobytes()


def test_an_episode_without_lidar_is_the_same_episode_without_the_scan():
    scene = load_scene("fountain")
    _, full = run(scene, seed=5, steps=40)
    episode = CrowdEpisode(scene, lidar=False)
    bare = [episode.reset(seed=5)] + [episode.step((0.4, 0.0)) for _ in range(40)]
    for (oa, ta), (ob, tb) in zip(full, bare, strict=True):
        assert ob.lidar.shape == (0,) and oa.lidar.shape == (360,)
        assert ta.xy.tobytes() == tb.xy.tobytes()
        assert oa.track_xy.tobytes() == ob.track_xy.tobytes()
        assert oa.odometry.tobytes() == ob.odometry.tobytes()


def test_nobody_starts_inside_geometry_or_on_top_of_someone():
    for name in ("fountain", "canteen", "conference"):
        scene = load_scene(name)
        _, [(_, truth)] = run(scene, seed=0, steps=0)
        radius = 0.25
        clearance = shapely.distance(shapely.points(truth.xy), scene.solid)
        assert np.all(clearance >= radius - 1e-6), name
        walls = shapely.MultiLineString([w for w in scene.walls])
        assert np.all(shapely.distance(shapely.points(truth.xy), walls) >= radius - 1e-6), name
        d = np.linalg.norm(truth.xy[:, None] - truth.xy[None], axis=2)
        np.fill_diagonal(d, np.inf)
        assert d.min() > 2 * radius - 1e-6, name
        # Nor on the robot (radius 0.2 m) at its start.
        to_robot = np.linalg.norm(truth.xy - truth.robot_pose[:2], axis=1)
        assert to_robot.min() > radius + 0.2, name


def test_fountain_keeps_its_density_and_nobody_jams():
    scene = load_scene("fountain")
    _, steps = run(scene, seed=0, steps=300)
    x0, y0, x1, y1 = scene.bounds
    stuck = np.zeros(scene.n_pedestrians)
    for _, truth in steps:
        inside = (
            (truth.xy[:, 0] >= x0)
            & (truth.xy[:, 0] <= x1)
            & (truth.xy[:, 1] >= y0)
            & (truth.xy[:, 1] <= y1)
        )
        density = inside.sum() / scene.area
        assert abs(density - 0.130) <= 0.013
        slow = np.linalg.norm(truth.velocity, axis=1) < 0.1
        stuck = np.where(slow, stuck + 0.1, 0.0)
    # Over 30 s nobody stands still for 10 s in a row (measured: 0 at seed 0).
    assert np.sum(stuck >= 10.0) <= 2
    speeds = np.linalg.norm(steps[-1][1].velocity, axis=1)
    assert speeds.mean() > 0.6


def test_lidar_sees_a_pedestrian_in_front_of_a_wall_and_the_wall_without():
    scene = parse_scene(WALL_SCENE, "wall.yaml")
    episode = CrowdEpisode(scene)
    obs, _ = episode.reset(seed=0)
    forward = np.argmin(np.abs(episode.lidar_angles))
    # The stander (radius 0.25) is 2 m ahead, in front of the wall 5 m ahead.
    assert obs.lidar[forward] == pytest.approx(1.75, abs=0.1)
    # Beams that miss the person reach the wall: 5 m / cos(angle).
    side = np.argmin(np.abs(episode.lidar_angles - 0.5))
    assert obs.lidar[side] == pytest.approx(5.0 / np.cos(episode.lidar_angles[side]), abs=0.1)


def test_lidar_noise_leaves_beams_that_hit_nothing_at_the_maximum_range():
    from crowdmap.sim.episode import EpisodeConfig
    from crowdmap.sim.navground_adapter import EngineConfig

    scene = load_scene("fountain")
    scans = {}
    for noise in (0.0, 0.02):
        config = EpisodeConfig(engine=EngineConfig(lidar_noise=noise))
        obs, _ = CrowdEpisode(scene, config).reset(seed=3)
        scans[noise] = obs.lidar
    exact, noisy = scans[0.0], scans[0.02]
    none = exact == 10.0
    assert none.sum() > 20  # a fountain scan has open directions
    assert np.array_equal(noisy == 10.0, none)  # no return stays no return
    error = noisy[~none] - exact[~none]
    assert 0.015 < error.std() < 0.025 and np.all(noisy < 10.0 + 1e-12)


def test_tracker_output_is_in_the_robot_frame():
    scene = parse_scene(WALL_SCENE, "wall.yaml")
    episode = CrowdEpisode(scene)
    obs, _ = episode.reset(seed=1, start=np.array([3.0, 3.0, np.pi / 2]))
    assert obs.track_ids.tolist() == [0]
    # The person at (5, 3) is 2 m to the robot's right when it faces north.
    np.testing.assert_allclose(obs.track_xy[0], [0.0, -2.0], atol=0.25)


def test_step_before_reset_and_bad_commands():
    episode = CrowdEpisode(parse_scene(WALL_SCENE, "wall.yaml"))
    with pytest.raises(InputError, match="reset"):
        episode.step([0.1, 0.0])
    episode.reset(seed=0)
    with pytest.raises(InputError, match="velocity"):
        episode.step([0.1, 0.0, 0.0])
    with pytest.raises(InputError, match="start"):
        episode.reset(seed=0, start=5)


def test_run_file_round_trip(tmp_path):
    scene = load_scene("canteen")
    episode = CrowdEpisode(scene)
    recorder = RunRecorder(scene, episode.config, seed=2)
    recorder.add(*episode.reset(seed=2))
    for _ in range(20):
        recorder.add(*episode.step([0.5, 0.0]))
    path = recorder.save(tmp_path / "run")
    assert path.name == "run.npz"
    loaded = RunFile.load(path)
    assert loaded.scene == scene and loaded.seed == 2
    assert loaded.time.shape == (21,) and loaded.robot_pose.shape == (21, 3)
    assert loaded.ped_id.size == 21 * scene.n_pedestrians
    tracks = loaded.tracks()
    assert tracks.n_pedestrians >= scene.n_pedestrians
    np.testing.assert_allclose(loaded.time, np.arange(21) * 0.1)


def test_run_file_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        RunFile.load(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(InputError, match=r"bad\.npz"):
        RunFile.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, format_version=np.int64(7))
    with pytest.raises(InputError, match="format_version 7"):
        RunFile.load(other)


def test_local_observations_match_the_truth_with_perfect_sensors():
    from crowdmap.geometry import angle_difference
    from crowdmap.observations import LocalObservations, robot_to_world_observations
    from crowdmap.sim.episode import EpisodeConfig, SensorConfig
    from crowdmap.sim.patrol import Patrol
    from crowdmap.sim.sensors import OdometryNoise

    scene = load_scene("fountain")
    perfect = SensorConfig(
        position_noise=0.0, detection_probability=1.0, odometry=OdometryNoise.none()
    )
    episode = CrowdEpisode(scene, EpisodeConfig(sensors=perfect))
    _, truth = episode.reset(seed=0)
    patrol, local = Patrol(scene.robot.patrol), LocalObservations()
    history = [truth]
    checked = 0
    for k in range(1, 151):
        obs, truth = episode.step(patrol.command(truth.robot_pose))
        history.append(truth)
        starts, rows = local.add(obs.time, obs.track_ids, obs.track_xy, obs.odometry)
        for t0, row in zip(starts, rows, strict=True):
            k0 = round(t0 / episode.dt)
            start, end = history[k0], history[k0 + 10]
            world = robot_to_world_observations(row[None], start.robot_pose)[0]
            i = int(np.argmin(np.linalg.norm(start.xy - world[:2], axis=1)))
            j = np.flatnonzero(end.ids == start.ids[i])
            if not j.size:
                continue
            d = end.xy[j[0]] - start.xy[i]
            assert np.linalg.norm(start.xy[i] - world[:2]) < 0.01
            if k > k0 + 10:
                # the person was occluded at the window's end, which was interpolated
                # linearly between the detections around it: a walker's curve is cut
                assert abs(world[2] - np.hypot(*d)) < 0.05
                continue
            assert abs(world[2] - np.hypot(*d)) < 0.01
            if np.hypot(*d) > 0.2:
                assert angle_difference(world[3], np.arctan2(d[1], d[0])) < np.deg2rad(0.5)
            checked += 1
    assert checked > 50


def test_canteen_aisle_keeps_right_in_the_ground_truth_map():
    from crowdmap.mapper import CrowdMapper
    from crowdmap.sim.birdseye import BirdsEyeCamera

    scene = load_scene("canteen")
    episode = CrowdEpisode(scene)
    _, truth = episode.reset(seed=0)
    camera, mapper = BirdsEyeCamera(), CrowdMapper(extent=scene.bounds)
    camera.add(truth)
    for _ in range(600):
        _, truth = episode.step([0.0, 0.0])
        mapper.partial_fit(camera.add(truth))
    flow = mapper.flow_map()
    cols = slice(30, 60)  # mid-aisle, away from the entrance and the counter
    south, north = flow.mode_angle[10, cols, 0], flow.mode_angle[13, cols, 0]
    # The main flow south of the centre line heads east, north of it west.
    assert np.nanmean(np.cos(south)) > 0.8
    assert np.nanmean(np.cos(north)) < -0.8


def test_same_seed_same_episode_across_processes():
    import subprocess
    import sys

    code = (
        "import hashlib, numpy as np\n"
        "from crowdmap.sim.scene import load_scene\n"
        "from crowdmap.sim.episode import CrowdEpisode\n"
        "e = CrowdEpisode(load_scene('canteen')); o, t = e.reset(seed=9)\n"
        "for _ in range(50): o, t = e.step([0.5, 0.1])\n"
        "h = hashlib.sha256(t.xy.tobytes() + t.robot_pose.tobytes() + o.lidar.tobytes()"
        " + o.track_xy.tobytes() + o.odometry.tobytes())\n"
        "print(h.hexdigest())\n"
    )
    runs = [
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
        for _ in range(2)
    ]
    assert runs[0] == runs[1] and len(runs[0].strip()) == 64


def test_replacing_the_state_recorder_changes_nothing(monkeypatch):
    import hashlib

    import crowdmap.sim.navground_adapter as adapter

    def digest(span: int) -> str:
        monkeypatch.setattr(adapter, "_RECORD_SPAN", span)
        episode = CrowdEpisode(load_scene("canteen"))
        obs, truth = episode.reset(seed=3)
        for _ in range(120):
            obs, truth = episode.step([0.4, 0.0])
        return hashlib.sha256(truth.xy.tobytes() + obs.lidar.tobytes()).hexdigest()

    assert digest(10**9) == digest(37)


def test_the_robot_keeps_its_drive_limits_and_bad_controls_are_refused():
    import math

    from crowdmap.errors import InputError
    from crowdmap.sim.episode import EpisodeConfig
    from crowdmap.sim.navground_adapter import EngineConfig, RobotControl
    from crowdmap.sim.patrol import Patrol

    scene = load_scene("fountain")
    episode = CrowdEpisode(scene, EpisodeConfig())
    _, truth = episode.reset(seed=3)
    patrol = Patrol(scene.robot.patrol)
    poses = [truth.robot_pose]
    for _ in range(150):
        _, truth = episode.step(patrol.command(truth.robot_pose))
        poses.append(truth.robot_pose)
    p = np.asarray(poses)
    dt = episode.dt
    turn = np.abs(np.angle(np.exp(1j * np.diff(p[:, 2])))) / dt
    speed = np.hypot(*np.diff(p[:, :2], axis=0).T) / dt
    limits = RobotControl()
    assert turn.max() <= limits.max_angular_speed * 1.01
    assert np.abs(np.diff(speed)).max() / dt <= limits.max_acceleration * 1.05
    for bad in ({"behavior": "teleport"}, {"max_acceleration": 0.0}, {"horizon": math.nan}):
        with pytest.raises(InputError, match=r"robot behavior|RobotControl\.(max_acc|horizon)"):
            EngineConfig(robot=RobotControl(**bad))


def test_the_pedestrians_time_horizon_reaches_their_avoidance():
    """Two people 2.9 m apart (within their 3 m sensing range) walk at each other at
    1.3 m/s, contact in about 0.9 s: with a 0.5 s horizon ORCA ignores the coming
    collision and they keep straight; with the configured 5 s they swerve at once."""
    from crowdmap.sim.navground_adapter import Engine, EngineConfig

    scene = parse_scene(WALL_SCENE.replace("[[8, 0], [8, 6]]", "[[0, 0], [12, 0]]"), "open")
    positions = np.array([[4.5, 3.0], [7.4, 3.02]])
    targets = np.array([[11.0, 3.0], [-1.0, 3.02]])

    def sideways(horizon: float) -> float:
        engine = Engine(
            scene,
            positions,
            np.full(2, 0.25),
            np.full(2, 1.3),
            np.zeros(2, dtype=np.int64),
            np.array([6.0, 0.6, 0.0]),  # the robot stands aside
            EngineConfig(horizon=horizon),
            seed=0,
        )
        engine.set_targets(targets)
        for _ in range(2):  # the first step starts them walking
            engine.step()
        _, velocities, _ = engine.states()
        return float(np.abs(velocities[:, 1]).max())

    assert sideways(0.5) < 0.01
    assert sideways(EngineConfig().horizon) > 0.1


def test_contacts_between_pedestrians_are_reported_and_not_as_the_robots():
    """The same two people head-on: with a 0.01 s horizon they swerve too late and touch,
    which the engine reports as a contact between pedestrians 0 and 1, not as the
    robot's; with the configured 5 s they pass without touching."""
    from crowdmap.sim.navground_adapter import Engine, EngineConfig

    scene = parse_scene(WALL_SCENE.replace("[[8, 0], [8, 6]]", "[[0, 0], [12, 0]]"), "open")

    def contacts(horizon: float) -> tuple[set[tuple[int, int]], list[str]]:
        engine = Engine(
            scene,
            np.array([[4.5, 3.0], [7.4, 3.02]]),
            np.full(2, 0.25),
            np.full(2, 1.3),
            np.zeros(2, dtype=np.int64),
            np.array([6.0, 0.6, 0.0]),
            EngineConfig(horizon=horizon),
            seed=0,
        )
        engine.set_targets(np.array([[11.0, 3.0], [-1.0, 3.02]]))
        pairs, robot_hits = set(), []
        for _ in range(40):
            robot_hits += engine.step()
            pairs |= {(int(i), int(j)) for i, j in engine.pedestrian_contacts}
        return pairs, robot_hits

    assert contacts(0.01) == ({(0, 1)}, [])
    assert contacts(EngineConfig().horizon) == (set(), [])
