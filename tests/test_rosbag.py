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
    assert res.returncode == 2 and "topics are for the rosbag format" in res.stderr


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
