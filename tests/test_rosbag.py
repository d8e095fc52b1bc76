"""ROS 2 bags: a simulated run written as a bag reads back to the same people and odometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _cli import crowdmap
from crowdmap import FlowMap, InputError
from crowdmap.datasets import read_tracks
from crowdmap.datasets.rosbag import read_rosbag, typestore, write_rosbag
from crowdmap.geometry import robot_to_world
from crowdmap.sim.episode import CrowdEpisode
from crowdmap.sim.scene import load_scene


@pytest.fixture(scope="module")
def episode() -> dict[str, np.ndarray]:
    """6 s of a robot driving through the canteen: odometry and detections."""
    ep = CrowdEpisode(load_scene("canteen"), lidar=False)
    obs, _ = ep.reset(seed=3)
    out: dict[str, list] = {"t": [], "odometry": [], "pt": [], "pid": [], "pxy": []}
    for k in range(60):
        obs, _ = ep.step([0.5, 0.1 * np.sin(k / 10)])
        out["t"].append(obs.time)
        out["odometry"].append(obs.odometry)
        out["pt"] += [obs.time] * len(obs.track_ids)
        out["pid"] += obs.track_ids.tolist()
        out["pxy"].append(obs.track_xy)
    return {
        "t": np.asarray(out["t"]),
        "odometry": np.asarray(out["odometry"]),
        "pt": np.asarray(out["pt"]),
        "pid": np.asarray(out["pid"]),
        "pxy": np.concatenate(out["pxy"]),
    }


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_written_bag_reads_back_to_the_same_people_and_odometry(tmp_path: Path, episode, storage):
    e = episode
    bag = write_rosbag(
        tmp_path / "bag", e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"], storage
    )
    rec = read_rosbag(bag)
    assert rec.frame == "odom"
    t0 = e["t"][0]
    np.testing.assert_allclose(rec.odometry[:, 0], e["t"] - t0, atol=1e-9)
    assert rec.tracks.clock == pytest.approx(t0, abs=1e-9)  # the bag's time of t = 0
    np.testing.assert_allclose(rec.odometry[:, 1:], e["odometry"], atol=1e-9)
    # the people come back in the odometry frame: each detection placed by its odometry pose
    step = np.searchsorted(e["t"], e["pt"])
    expected = np.array(
        [
            robot_to_world(xy[None], e["odometry"][k])[0]
            for xy, k in zip(e["pxy"], step, strict=True)
        ]
    )
    got = {
        (int(i), round(float(t), 6)): xy
        for i, t, xy in zip(rec.tracks.id, rec.tracks.t, rec.tracks.xy, strict=True)
    }
    names = {}  # bag ids are re-numbered in order of appearance
    for pid, t, xy in zip(e["pid"], e["pt"] - t0, expected, strict=True):
        key = (names.setdefault(int(pid), len(names)), round(float(t), 6))
        np.testing.assert_allclose(got[key], xy, atol=1e-9)
    assert len(got) == len(expected)
    # read_tracks and the CLI read it as any recording
    assert len(read_tracks(bag, "rosbag").id) == len(expected)
    made = crowdmap("map", bag, "--format", "rosbag", "--out", tmp_path / "m.npz")
    assert made.returncode == 0, made.stderr
    assert np.sum(FlowMap.load(tmp_path / "m.npz").n_modes > 0) >= 1  # 6 s of people


def test_simulate_writes_a_bag(tmp_path: Path):
    res = crowdmap(
        "simulate",
        "canteen",
        "--duration",
        "3",
        "--out",
        tmp_path / "run.npz",
        "--rosbag",
        tmp_path / "bag",
    )
    assert res.returncode == 0, res.stderr
    assert len(read_rosbag(tmp_path / "bag").odometry) == 31  # 0 s and 30 steps


def _bag_with(tmp_path: Path, frame: str) -> Path:
    """A bag of one People message (people_msgs) in `frame`, and odometry."""
    from rosbags.rosbag2 import Writer

    store = typestore()
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=1, nanosec=0)
    header = types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    point = types["geometry_msgs/msg/Point"]
    person = types["people_msgs/msg/Person"](
        name="ada", position=point(x=1.0, y=2.0, z=0.0), velocity=point(x=0.0, y=0.0, z=0.0),
        reliability=1.0, tagnames=[], tags=[],
    )  # fmt: skip
    msg = types["people_msgs/msg/People"](header=header, people=[person])
    path = tmp_path / f"bag_{frame}"
    with Writer(path, version=9) as writer:
        conn = writer.add_connection("/people", "people_msgs/msg/People", typestore=store)
        writer.write(conn, 10**9, store.serialize_cdr(msg, "people_msgs/msg/People"))
    return path


def test_people_msgs_in_a_fixed_frame_need_no_odometry(tmp_path: Path):
    rec = read_rosbag(_bag_with(tmp_path, "map"))
    assert rec.frame == "map" and rec.tracks.xy.tolist() == [[1.0, 2.0]] and len(rec.odometry) == 0


def test_bad_bags_name_the_problem(tmp_path: Path, episode):
    e = episode
    bag = write_rosbag(tmp_path / "bag", e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"])
    with pytest.raises(InputError, match=r"no topic '/people'; the bag has /odom \(nav_msgs"):
        read_rosbag(bag, people_topic="/people")
    with pytest.raises(InputError, match=r"/odom: type nav_msgs/msg/Odometry, expected"):
        read_rosbag(bag, people_topic="/odom")
    with pytest.raises(InputError, match=r"not a readable ROS 2 bag"):
        (tmp_path / "junk").mkdir()
        read_rosbag(tmp_path / "junk")
    with pytest.raises(InputError, match=r"exists; a bag is written into a new folder"):
        write_rosbag(bag, e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"])
    res = crowdmap("map", tmp_path / "nosuch", "--format", "rosbag", "--out", tmp_path / "m.npz")
    assert res.returncode == 2 and "no such file" in res.stderr
    # the CLI names topics; they are refused for other formats
    args = ("map", bag, "--format", "rosbag", "--out", tmp_path / "m.npz")
    res = crowdmap(*args, "--people-topic", "/people")
    assert res.returncode == 2 and "no topic '/people'; the bag has /odom" in res.stderr
    res = crowdmap(*args, "--people-topic", "/tracked_persons", "--odometry-topic", "/odom")
    assert res.returncode == 0, res.stderr
    res = crowdmap("map", bag, "--people-topic", "/people", "--out", tmp_path / "m2.npz")
    assert res.returncode == 2 and "topics and frames are for the rosbag format" in res.stderr


def test_a_truncated_bag_is_one_line(tmp_path: Path, episode):
    e = episode
    for storage in ("sqlite3", "mcap"):
        bag = write_rosbag(
            tmp_path / storage, e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"], storage
        )
        data = next(f for f in bag.iterdir() if f.suffix in (".db3", ".mcap"))
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
        res = crowdmap("map", bag, "--format", "rosbag", "--out", tmp_path / "m.npz")
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert "Traceback" not in res.stderr and str(bag) in res.stderr
        assert not (tmp_path / "m.npz").exists()


def test_a_failed_write_leaves_no_bag(tmp_path: Path, episode, monkeypatch):
    import crowdmap.datasets.rosbag as module

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(module, "_write_messages", broken)
    e = episode
    with pytest.raises(OSError, match="disk full"):
        write_rosbag(tmp_path / "bag", e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"])
    assert list(tmp_path.iterdir()) == []


def test_laser_scans_are_read_with_their_angles(tmp_path: Path):
    from rosbags.rosbag2 import Writer

    store = typestore()
    types = store.types
    path = _bag_with(tmp_path, "map")  # one People message at 1 s
    scans = tmp_path / "scans"
    with Writer(scans, version=9) as writer:
        people = writer.add_connection("/people", "people_msgs/msg/People", typestore=store)
        laser = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        from rosbags.rosbag2 import Reader

        with Reader(path) as reader:  # copy the People message
            for _, stamp, raw in reader.messages():
                writer.write(people, stamp, raw)
        for k in range(3):
            stamp = types["builtin_interfaces/msg/Time"](sec=1, nanosec=k * 100_000_000)
            msg = types["sensor_msgs/msg/LaserScan"](
                header=types["std_msgs/msg/Header"](stamp=stamp, frame_id="base_laser"),
                angle_min=-1.0, angle_max=1.0, angle_increment=0.5, time_increment=0.0,
                scan_time=0.1, range_min=0.1, range_max=10.0,
                ranges=np.array([1.0, 2.0, 50.0, np.inf, 0.05], dtype=np.float32),
                intensities=np.zeros(5, dtype=np.float32),
            )  # fmt: skip
            writer.write(
                laser, 10**9 + k * 10**8, store.serialize_cdr(msg, "sensor_msgs/msg/LaserScan")
            )
    rec = read_rosbag(scans)
    np.testing.assert_allclose(rec.scan_time, [0.0, 0.1, 0.2], atol=1e-9)
    np.testing.assert_allclose(rec.scan_angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert rec.scans.shape == (3, 5)
    np.testing.assert_array_equal(np.isnan(rec.scans[0]), [False, False, True, True, True])
    assert rec.scans[0, 1] == pytest.approx(2.0)
    assert len(read_rosbag(_bag_with(tmp_path / "x", "map")).scans) == 0  # no scan topic


def _rotation(yaw: float, pitch: float = 0.0) -> np.ndarray:
    """The 3x3 rotation of yaw about z after pitch about y (z-y order, as R = Rz @ Ry)."""
    cz, sz, cy, sy = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return rz @ ry


def _quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return float(x), float(y), float(z), float(w)


def _tf_bag(tmp_path: Path, people_frame: str, transforms, odometry=True, name="tfbag") -> Path:
    """A bag: odometry at 0..2 s (x = t, yaw = 0.5 t), one person per 0.5 s at (1, 2, 0.3)
    in `people_frame`, and tf messages ``(topic, t, parent, child, translation, R)``."""
    from rosbags.rosbag2 import Writer

    store = typestore()
    ty = store.types
    geo = {k: ty[f"geometry_msgs/msg/{k}"] for k in ("Point", "Quaternion", "Pose", "Vector3")}

    def header(t: float, frame: str):
        ns = round(t * 1e9)
        stamp = ty["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return ty["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def quat(r: np.ndarray):
        x, y, z, w = _quaternion(r)
        return geo["Quaternion"](x=x, y=y, z=z, w=w)

    path = tmp_path / name
    zero = geo["Vector3"](x=0.0, y=0.0, z=0.0)
    cov = np.zeros(36)
    with Writer(path, version=9) as writer:
        c_people = writer.add_connection("/people", "people_msgs/msg/People", typestore=store)
        if odometry:
            c_odo = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
            for k in range(21):
                t = 1 + 0.1 * k
                pose = geo["Pose"](
                    position=geo["Point"](x=t - 1, y=0.0, z=0.0),
                    orientation=quat(_rotation(0.5 * (t - 1))),
                )
                msg = ty["nav_msgs/msg/Odometry"](
                    header=header(t, "odom"),
                    child_frame_id="base_link",
                    pose=ty["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                    twist=ty["geometry_msgs/msg/TwistWithCovariance"](
                        twist=ty["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                        covariance=cov,
                    ),
                )
                writer.write(
                    c_odo, round(t * 1e9), store.serialize_cdr(msg, "nav_msgs/msg/Odometry")
                )
        conns = {}
        for topic, t, parent, child, xyz, r in transforms:
            if topic not in conns:
                conns[topic] = writer.add_connection(
                    topic, "tf2_msgs/msg/TFMessage", typestore=store
                )
            stamped = ty["geometry_msgs/msg/TransformStamped"](
                header=header(t, parent),
                child_frame_id=child,
                transform=ty["geometry_msgs/msg/Transform"](
                    translation=geo["Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]), rotation=quat(r)
                ),
            )
            msg = ty["tf2_msgs/msg/TFMessage"](transforms=[stamped])
            writer.write(
                conns[topic], round(t * 1e9), store.serialize_cdr(msg, "tf2_msgs/msg/TFMessage")
            )
        for k in range(5):
            t = 1 + 0.5 * k
            person = ty["people_msgs/msg/Person"](
                name="ada", position=geo["Point"](x=1.0, y=2.0, z=0.3),
                velocity=geo["Point"](x=0.0, y=0.0, z=0.0), reliability=1.0, tagnames=[], tags=[],
            )  # fmt: skip
            msg = ty["people_msgs/msg/People"](header=header(t, people_frame), people=[person])
            writer.write(
                c_people, round(t * 1e9), store.serialize_cdr(msg, "people_msgs/msg/People")
            )
    return path


def test_tf_places_people_seen_in_a_tilted_sensor_frame(tmp_path: Path):
    # a laser 0.3 m ahead and 0.5 m up, turned 90 degrees left and pitched down 0.2 rad
    mount = _rotation(np.pi / 2, 0.2)
    offset = np.array([0.3, 0.1, 0.5])
    bag = _tf_bag(tmp_path, "laser", [("/tf_static", 0.5, "base_link", "laser", offset, mount)])
    rec = read_rosbag(bag)
    assert rec.frame == "odom"
    point = np.array([1.0, 2.0, 0.3])
    for t, xy in zip(rec.tracks.t, rec.tracks.xy, strict=True):
        in_base = mount @ point + offset
        in_odom = _rotation(0.5 * t) @ in_base + [t, 0.0, 0.0]  # the odometry at t
        np.testing.assert_allclose(xy, in_odom[:2], atol=1e-9)
    assert len(rec.tracks.t) == 5


def _corridor_map(tmp_path: Path) -> Path:
    out = tmp_path / "corridor.npz"
    assert crowdmap("map", "--out", out).returncode == 0
    return out


def test_tf_interpolates_a_moving_frame_above_the_odometry(tmp_path: Path):
    # people in "map"; map -> odom drifts from (0, 0) at 1 s to (2, 0) and 90 degrees at 3 s
    moves = [
        ("/tf", 1.0, "map", "odom", (0.0, 0.0, 0.0), _rotation(0.0)),
        ("/tf", 3.0, "map", "odom", (2.0, 0.0, 0.0), _rotation(np.pi / 2)),
    ]
    rec = read_rosbag(_tf_bag(tmp_path, "map", moves))
    for t, xy in zip(rec.tracks.t, rec.tracks.xy, strict=True):
        s = t / 2  # share of the way from 1 s to 3 s (bag time 0 is 1 s)
        r, p = _rotation(s * np.pi / 2), np.array([2.0 * s, 0.0, 0.0])
        np.testing.assert_allclose(xy, (r.T @ (np.array([1.0, 2.0, 0.3]) - p))[:2], atol=1e-9)
    # asked for in their own frame, they stay where the tracker put them
    bag = Path(rec.tracks.source)
    in_map = read_rosbag(bag, frame="map")
    assert in_map.frame == "map" and in_map.odometry_frame == "odom"
    np.testing.assert_allclose(in_map.tracks.xy, [[1.0, 2.0]] * 5)
    res = crowdmap("map", bag, "--format", "rosbag", "--frame", "lab", "--out", tmp_path / "m.npz")
    assert res.returncode == 2 and "cannot be placed in 'lab'" in res.stderr
    with pytest.raises(InputError, match="a replay reads them in the odometry frame 'odom'"):
        from crowdmap.experiments.replay import replay_bag

        replay_bag(in_map, FlowMap.load(_corridor_map(tmp_path)), start_pose=(0, 0, 0))


def test_tf_without_odometry_reads_people_in_the_fixed_frame_above_them(tmp_path: Path):
    moves = [
        ("/tf", 1 + 0.5 * k, "odom", "base_link", (k, 0.0, 0.0), _rotation(0.0)) for k in range(5)
    ]
    rec = read_rosbag(_tf_bag(tmp_path, "base_link", moves, odometry=False))
    assert rec.frame == "odom" and len(rec.odometry) == 0
    np.testing.assert_allclose(rec.tracks.xy, [[1.0 + k, 2.0] for k in range(5)], atol=1e-9)


def test_people_tf_cannot_place_are_one_line_naming_the_frame(tmp_path: Path):
    res = crowdmap(
        "map", _tf_bag(tmp_path, "camera", []), "--format", "rosbag", "--out", tmp_path / "m.npz"
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "people in frame 'camera' at 0 s cannot be placed in 'odom'" in res.stderr
    assert (
        "no transform from 'camera' to 'odom'" in res.stderr
        and "tf frames: base_link, odom" in res.stderr
    )
    # a moving transform known only for part of the bag is not extrapolated
    late = [
        ("/tf", 2.0, "base_link", "cam", (0, 0, 0), _rotation(0)),
        ("/tf", 3.0, "base_link", "cam", (0, 0, 0), _rotation(0)),
    ]
    with pytest.raises(
        InputError, match=r"at 0 s cannot be placed.*outside its transforms \(1 to 2 s\)"
    ):
        read_rosbag(_tf_bag(tmp_path, "cam", late, name="late"))
    twice = [
        ("/tf_static", 1.0, "base_link", "cam", (0, 0, 0), _rotation(0)),
        ("/tf_static", 1.0, "odom", "cam", (0, 0, 0), _rotation(0)),
    ]
    with pytest.raises(
        InputError, match=r"tf: frame 'cam' has two parents, 'base_link' and 'odom'"
    ):
        read_rosbag(_tf_bag(tmp_path, "cam", twice, name="twice"))
    # people in the robot frame with neither odometry nor tf
    with pytest.raises(InputError, match=r"people in the robot frame 'base_link' need an odometry"):
        read_rosbag(_tf_bag(tmp_path, "base_link", [], odometry=False, name="bare"))


def test_a_written_bag_has_tf_and_the_true_pose(tmp_path: Path, episode):
    from rosbags.rosbag2 import Reader

    e = episode
    truth = e["odometry"] + [1.0, -2.0, 0.1]  # any other trajectory
    bag = write_rosbag(
        tmp_path / "bag", e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"], truth=truth
    )
    rec = read_rosbag(bag, truth_topic="/ground_truth")
    assert rec.frame == "odom"  # /odom is taken among two odometry topics
    np.testing.assert_allclose(rec.truth[:, 1:3], truth[:, :2], atol=1e-9)
    np.testing.assert_allclose(np.cos(rec.truth[:, 3] - truth[:, 2]), 1.0, atol=1e-12)
    store = typestore()
    with Reader(bag) as reader:
        tf = [
            store.deserialize_cdr(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == "/tf"
        ]
    assert len(tf) == len(e["t"])
    last = tf[-1].transforms[0]
    assert (last.header.frame_id, last.child_frame_id) == ("odom", "base_link")
    assert last.transform.translation.x == pytest.approx(e["odometry"][-1, 0])
    # people placed by the true pose instead: the robot's frame moves with /ground_truth
    by_truth = read_rosbag(bag, odometry_topic="/ground_truth")
    assert by_truth.frame == "map"
    first = np.flatnonzero(e["pt"] == e["t"][0])
    np.testing.assert_allclose(
        np.sort(by_truth.tracks.xy[by_truth.tracks.t == 0][:, 0]),
        np.sort(robot_to_world(e["pxy"][first], truth[0])[:, 0]),
        atol=1e-9,
    )


def test_replay_localize_runs_on_a_bags_own_robot(tmp_path: Path):
    bag = tmp_path / "bag"
    res = crowdmap(
        "simulate",
        "canteen",
        "--duration",
        "40",
        "--seed",
        "5",
        "--out",
        tmp_path / "run.npz",
        "--rosbag",
        bag,
    )
    assert res.returncode == 0, res.stderr
    made = crowdmap(
        "map",
        bag,
        "--format",
        "rosbag",
        "--odometry-topic",
        "/ground_truth",
        "--resolution",
        "0.5",
        "--out",
        tmp_path / "m.npz",
    )
    assert made.returncode == 0, made.stderr
    args = ("replay-localize", bag, "--format", "rosbag", "--map", tmp_path / "m.npz")
    res = crowdmap(*args, "--truth-topic", "/ground_truth", "--json", "--out", tmp_path / "t.csv")
    assert res.returncode == 0, res.stderr
    import json

    errors = json.loads(res.stdout)
    assert errors["track"] is None and errors["duration"] == pytest.approx(40.0, abs=0.2)
    assert 0 < errors["odometry"]["rmse"] < 5 and 0 < errors["crowd"]["rmse"] < 5
    rows = np.genfromtxt(tmp_path / "t.csv", delimiter=",", names=True)
    run = np.load(tmp_path / "run.npz")
    np.testing.assert_allclose(
        [rows["truth_x"][0], rows["truth_y"][0]], run["robot_pose"][0, :2], atol=1e-9
    )
    # the odometry baseline is the bag's odometry moved to the true start
    np.testing.assert_allclose(
        [rows["odometry_x"][0], rows["odometry_y"][0]], run["robot_pose"][0, :2], atol=1e-9
    )
    step = np.hypot(np.diff(rows["odometry_x"]), np.diff(rows["odometry_y"]))
    odo = run["odometry"]
    np.testing.assert_allclose(
        step.sum(), np.hypot(*np.diff(odo[:, :2], axis=0).T).sum(), rtol=1e-3
    )
    # without truth the start pose is needed, and then final poses are printed
    res = crowdmap(*args)
    assert res.returncode == 2 and "--start-pose" in res.stderr and "no truth topic" in res.stderr
    start = ",".join(str(v) for v in run["robot_pose"][0])
    res = crowdmap(*args, "--start-pose", start)
    assert res.returncode == 0 and "no truth: final poses" in res.stdout
    res = crowdmap(*args, "--track", "3")
    assert res.returncode == 2 and "a bag replays its own robot" in res.stderr


def test_a_replay_refuses_truth_that_does_not_cover_it(tmp_path: Path, episode):
    from crowdmap.experiments.replay import replay_bag

    e = episode
    late = e["t"] >= e["t"][30]  # truth for the second half only
    bag = write_rosbag(
        tmp_path / "bag", e["t"], e["odometry"], e["pt"], e["pid"], e["pxy"], truth=e["odometry"]
    )
    rec = read_rosbag(bag, truth_topic="/ground_truth")
    import dataclasses

    half = dataclasses.replace(rec, truth=rec.truth[late])
    flow_map = FlowMap.load(_corridor_map(tmp_path))
    with pytest.raises(InputError, match=r"the truth covers 3 to 5.9 s, the replay 0 to 5.9 s"):
        replay_bag(half, flow_map)
    assert replay_bag(half, flow_map, start=3.0).truth is not None  # within it: fine
    early = dataclasses.replace(rec, truth=rec.truth[~late])  # the first half only
    with pytest.raises(InputError, match=r"the truth covers 0 to 2.9 s, the replay 0 to 5.9 s"):
        replay_bag(early, flow_map)
