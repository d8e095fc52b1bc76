"""ROS 2 bags in and out: tracked people and wheel odometry (rosbags, pure Python).

A robot records what crowdmap needs as ROS 2 messages; `read_rosbag` reads them from a bag
(a folder with ``metadata.yaml`` and its ``.db3`` or ``.mcap`` files, or one ``.mcap``
file) without a ROS install:

- tracked people from ``people_msgs/msg/People`` (ids from each person's ``name``) or
  ``spencer_tracking_msgs/msg/TrackedPersons`` (``track_id``); their definitions are
  registered from text;
- odometry from ``nav_msgs/msg/Odometry``: the pose (x, y, yaw) of ``child_frame_id``
  (the robot) in ``header.frame_id`` (the odometry frame);
- laser scans from ``sensor_msgs/msg/LaserScan``: ranges and beam angles in the scanner's
  frame (beams outside [range_min, range_max] as NaN).

People are returned in the odometry frame. Trackers publish them either there or in the
robot's frame (the odometry's ``child_frame_id``, ``base_link``); the latter are moved into
the odometry frame with the odometry pose interpolated at each message's time (people
outside the odometry's time span are refused). Other frames would need tf, which is not
read: the reader refuses them, naming the frame. A bag without odometry is read in its
people's own frame, which must be one fixed frame (not ``base_link`` or
``base_footprint``). Times are the bag's receive times, in seconds from the first message
read.

`write_rosbag` writes the same message types (people as ``TrackedPersons`` in the robot
frame, as a tracker on the robot would), so a crowdmap run opens in ROS tools
(``crowdmap simulate --rosbag OUT``).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._extras import require
from crowdmap.errors import InputError, file_error
from crowdmap.geometry import robot_to_world, wrap_angle
from crowdmap.tracks import Tracks

PEOPLE = "people_msgs/msg/People"
TRACKED_PERSONS = "spencer_tracking_msgs/msg/TrackedPersons"
ODOMETRY = "nav_msgs/msg/Odometry"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
#: Frames that move with the robot (REP 105): people there need odometry to be placed.
ROBOT_FRAMES = ("base_link", "base_footprint")

#: The tracker messages' definitions (ROS 2 versions of people_msgs and spencer_tracking_msgs).
_DEFINITIONS = {
    "people_msgs/msg/Person": (
        "string name\ngeometry_msgs/Point position\ngeometry_msgs/Point velocity\n"
        "float64 reliability\nstring[] tagnames\nstring[] tags\n"
    ),
    PEOPLE: "std_msgs/Header header\npeople_msgs/Person[] people\n",
    "spencer_tracking_msgs/msg/TrackedPerson": (
        "uint64 track_id\nbool is_occluded\nbool is_matched\nuint64 detection_id\n"
        "builtin_interfaces/Duration age\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist\n"
    ),
    TRACKED_PERSONS: "std_msgs/Header header\nspencer_tracking_msgs/TrackedPerson[] tracks\n",
}


def typestore() -> Any:
    """A ROS 2 Humble typestore with the tracker messages registered."""
    require("rosbags", "ros")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in _DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@dataclass(frozen=True)
class BagRecording:
    """What `read_rosbag` read.

    Attributes
    ----------
    tracks
        The people, odometry frame, times s from the first message.
    odometry : (T, 4)
        [t s, x m, y m, yaw rad] of the robot in the odometry frame (empty without an
        odometry topic).
    frame
        The odometry frame's name (the people's frame without odometry).
    scan_time : (S,)
        Times of the laser scans, s (empty without a scan topic).
    scans : (S, B)
        Their ranges, m (NaN where a beam returned nothing finite), in the scanner's frame.
    scan_angles : (B,)
        The beams' angles in the scanner's frame, rad (the first scan's; every scan must
        have as many beams).
    """

    tracks: Tracks
    odometry: NDArray[np.float64]
    frame: str
    scan_time: NDArray[np.float64]
    scans: NDArray[np.float64]
    scan_angles: NDArray[np.float64]


def read_rosbag(
    path: str | PathLike[str],
    people_topic: str | None = None,
    odometry_topic: str | None = None,
    scan_topic: str | None = None,
) -> BagRecording:
    """Read tracked people and odometry from a ROS 2 bag (see the module docstring).

    Parameters
    ----------
    path
        The bag: its folder, or an ``.mcap`` file.
    people_topic, odometry_topic, scan_topic
        The topics; None takes the bag's only topic of a people type (`PEOPLE` or
        `TRACKED_PERSONS`), its only `ODOMETRY` topic (none is fine when the people
        are in a fixed frame) and its only `LASER_SCAN` topic (none is fine).

    Raises
    ------
    InputError
        Naming the bag, for a missing or unreadable bag, a topic it does not have (with
        the topics it has), a topic of another type, people in a frame it cannot place,
        or a message with a non-finite position.
    """
    require("rosbags", "ros")
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.serde import SerdeError

    p = Path(path)
    if not p.exists():
        raise file_error(p, None, "no such file or folder")
    store = typestore()
    try:
        reader = Reader(p)
        reader.open()
    except Exception as exc:  # rosbags raises its own errors and OSErrors alike
        raise file_error(p, None, f"not a readable ROS 2 bag ({exc})") from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        people = _topic(p, topics, people_topic, (PEOPLE, TRACKED_PERSONS), "people")
        odom = _topic(p, topics, odometry_topic, (ODOMETRY,), "odometry", required=False)
        scan = _topic(p, topics, scan_topic, (LASER_SCAN,), "scan", required=False)
        wanted = [c for c in reader.connections if c.topic in (people, odom, scan)]
        scan_rows: list[tuple[float, NDArray[np.float64]]] = []
        angles: NDArray[np.float64] | None = None
        odo_rows: list[tuple[float, float, float, float]] = []
        odo_frames: tuple[str, str] | None = None
        groups: list[tuple[float, str, list[tuple[str, float, float]]]] = []
        for conn, stamp, raw in _messages(p, reader, wanted, (ReaderError, SerdeError)):
            t = stamp * 1e-9
            try:
                msg = store.deserialize_cdr(raw, conn.msgtype)
            except SerdeError as exc:
                raise file_error(
                    p, None, f"{conn.topic}: damaged message at {t:g} s ({exc})"
                ) from None
            if conn.topic == scan:
                ranges = np.asarray(msg.ranges, dtype=np.float64)
                if angles is None:
                    angles = msg.angle_min + msg.angle_increment * np.arange(ranges.size)
                if ranges.size != angles.size:
                    raise file_error(
                        p, None, f"{scan}: {ranges.size} beams at {t:g} s, {angles.size} before"
                    )
                usable = np.isfinite(ranges) & (ranges >= msg.range_min) & (ranges <= msg.range_max)
                scan_rows.append((t, np.where(usable, ranges, np.nan)))
            elif conn.topic == odom:
                q = msg.pose.pose.orientation
                yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                pos = msg.pose.pose.position
                odo_rows.append((t, pos.x, pos.y, yaw))
                odo_frames = (msg.header.frame_id, msg.child_frame_id)
            elif conn.msgtype == PEOPLE:
                items = [(str(x.name), x.position.x, x.position.y) for x in msg.people]
                groups.append((t, msg.header.frame_id, items))
            else:
                items = [
                    (str(x.track_id), x.pose.pose.position.x, x.pose.pose.position.y)
                    for x in msg.tracks
                ]
                groups.append((t, msg.header.frame_id, items))
    finally:
        reader.close()
    if not groups:
        raise file_error(p, None, f"{people}: no messages")
    odometry = np.array(odo_rows, dtype=np.float64).reshape(-1, 4)
    t0 = min(min(g[0] for g in groups), odometry[:, 0].min() if len(odometry) else math.inf)
    odometry[:, 0] -= t0
    beams = 0 if angles is None else angles.size
    return BagRecording(
        _tracks(p, people, groups, t0, odometry, odo_frames),
        odometry,
        odo_frames[0] if odo_frames else groups[0][1],
        np.array([t - t0 for t, _ in scan_rows], dtype=np.float64),
        np.array([r for _, r in scan_rows]) if scan_rows else np.zeros((0, beams)),
        np.zeros(0) if angles is None else angles,
    )


def _messages(
    p: Path, reader: Any, wanted: list[Any], errors: tuple[type[BaseException], ...]
) -> Any:
    """The bag's messages on `wanted`, a damaged one as an InputError naming the bag."""
    try:
        yield from reader.messages(connections=wanted)
    except errors as exc:
        raise file_error(p, None, f"damaged bag ({exc})") from None


def _topic(
    p: Path,
    topics: dict[str, str],
    name: str | None,
    types: tuple[str, ...],
    what: str,
    required: bool = True,
) -> str | None:
    have = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "none"
    if name is not None:
        if name not in topics:
            raise file_error(p, None, f"no topic {name!r}; the bag has {have}")
        if topics[name] not in types:
            raise file_error(p, None, f"{name}: type {topics[name]}, expected {' or '.join(types)}")
        return name
    found = [t for t, m in topics.items() if m in types]
    if len(found) == 1:
        return found[0]
    if not found and not required:
        return None
    argument = f"{what}_topic"
    reason = "no topic" if not found else f"{len(found)} topics"
    raise file_error(
        p,
        None,
        f"{reason} of {what} type {' or '.join(types)} (topics: {have}); "
        f"read_rosbag's {argument} names one",
    )


def _tracks(
    p: Path,
    topic: str | None,
    groups: list[tuple[float, str, list[tuple[str, float, float]]]],
    t0: float,
    odometry: NDArray[np.float64],
    frames: tuple[str, str] | None,
) -> Tracks:
    """The people of every message as Tracks in the odometry frame."""
    names: dict[str, int] = {}
    first_frame = groups[0][1]
    ids: list[int] = []
    ts: list[float] = []
    xys: list[NDArray[np.float64]] = []
    for t, frame, items in groups:
        if not items:
            continue
        xy = np.array([(x, y) for _, x, y in items], dtype=np.float64)
        if not np.all(np.isfinite(xy)):
            raise file_error(p, None, f"{topic}: a person's position is not finite at {t - t0:g} s")
        if frames is not None and frame == frames[1]:
            if not odometry[0, 0] - 1e-6 <= t - t0 <= odometry[-1, 0] + 1e-6:
                raise file_error(
                    p, None, f"{topic}: people at {t - t0:g} s, outside the odometry's time span"
                )
            xy = robot_to_world(xy, _pose_at(odometry, t - t0))
        elif frames is not None and frame != frames[0]:
            raise file_error(
                p,
                None,
                f"{topic}: people in frame {frame!r}; expected the odometry frame "
                f"{frames[0]!r} or the robot's {frames[1]!r} (tf is not read)",
            )
        elif frames is None and frame != first_frame:
            raise file_error(
                p,
                None,
                f"{topic}: people in frames {first_frame!r} and {frame!r}, and no odometry "
                "to relate them (tf is not read)",
            )
        elif frames is None and frame in ROBOT_FRAMES:
            raise file_error(
                p,
                None,
                f"{topic}: people in the robot frame {frame!r} need an odometry topic to be placed",
            )
        ids.extend(names.setdefault(n, len(names)) for n, _, _ in items)
        ts.extend([t - t0] * len(items))
        xys.append(xy)
    if not xys:
        raise file_error(p, None, f"{topic}: no person in any message")
    pid, pt, pxy = np.asarray(ids, dtype=np.int64), np.asarray(ts), np.concatenate(xys)
    order = np.lexsort((pt, pid))
    pid, pt, pxy = pid[order], pt[order], pxy[order]
    twice = np.flatnonzero((np.diff(pid) == 0) & (np.diff(pt) <= 0))
    if twice.size:
        k = twice[0]
        name = next(n for n, i in names.items() if i == pid[k])
        raise file_error(p, None, f"{topic}: person {name!r} twice at {pt[k]:g} s")
    return Tracks(pid, pt, pxy, source=str(p))


def _pose_at(odometry: NDArray[np.float64], t: float) -> NDArray[np.float64]:
    """The odometry pose (x, y, yaw) at time `t`, linearly interpolated (yaw unwrapped)."""
    if len(odometry) == 0:
        raise InputError("people in the robot frame need an odometry topic to be placed")
    yaw = np.unwrap(odometry[:, 3])
    return np.array(
        [
            np.interp(t, odometry[:, 0], odometry[:, 1]),
            np.interp(t, odometry[:, 0], odometry[:, 2]),
            wrap_angle(float(np.interp(t, odometry[:, 0], yaw))),
        ]
    )


def write_rosbag(
    path: str | PathLike[str],
    time: ArrayLike,
    odometry: ArrayLike,
    people_t: ArrayLike,
    people_id: ArrayLike,
    people_xy: ArrayLike,
    storage: str = "sqlite3",
    people_topic: str = "/tracked_persons",
    odometry_topic: str = "/odom",
) -> Path:
    """Write odometry and tracked people as a ROS 2 bag.

    Parameters
    ----------
    path
        The bag folder to create (it must not exist).
    time, odometry
        Shape (T,) s and (T, 3): the odometry pose (x m, y m, yaw rad) at each time, as
        ``nav_msgs/msg/Odometry`` from ``odom`` to ``base_link``.
    people_t, people_id, people_xy
        Shape (D,), (D,), (D, 2): each detection's time s, track id and position in the
        robot frame, m; one ``TrackedPersons`` message (frame ``base_link``) per time.
    storage
        ``"sqlite3"`` (``.db3``, the ROS 2 default) or ``"mcap"``.

    Returns
    -------
    Path
        The bag folder.
    """
    require("rosbags", "ros")
    from rosbags.rosbag2 import StoragePlugin

    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    if storage not in plugins:
        raise InputError(f"storage: expected 'sqlite3' or 'mcap', got {storage!r}")
    p = Path(path)
    if p.exists():
        raise file_error(p, None, "exists; a bag is written into a new folder")
    t = np.asarray(time, dtype=np.float64).reshape(-1)
    odo = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
    pt = np.asarray(people_t, dtype=np.float64).reshape(-1)
    pid = np.asarray(people_id, dtype=np.int64).reshape(-1)
    pxy = np.asarray(people_xy, dtype=np.float64).reshape(-1, 2)
    if len(t) != len(odo) or not (len(pt) == len(pid) == len(pxy)):
        raise InputError("write_rosbag: time/odometry and the people arrays need equal lengths")
    store = typestore()
    topics = (people_topic, odometry_topic)
    # written in a temporary folder beside, moved to `p` when complete: a failure leaves
    # no half-written bag (and no folder that would block the next try)
    p.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(dir=p.parent, prefix=f".{p.name}."))
    try:
        _write_messages(scratch / p.name, plugins[storage], store, t, odo, pt, pid, pxy, topics)
        os.replace(scratch / p.name, p)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return p


def _write_messages(
    p: Path,
    plugin: Any,
    store: Any,
    t: NDArray[np.float64],
    odo: NDArray[np.float64],
    pt: NDArray[np.float64],
    pid: NDArray[np.int64],
    pxy: NDArray[np.float64],
    topics: tuple[str, str],
) -> None:
    """The messages of `write_rosbag` into a new bag at `p`."""
    from rosbags.rosbag2 import Writer

    people_topic, odometry_topic = topics
    types = store.types
    header, stamp_type = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    geo = {k: types[f"geometry_msgs/msg/{k}"] for k in (
        "Point", "Quaternion", "Pose", "PoseWithCovariance", "Vector3", "Twist",
        "TwistWithCovariance",
    )}  # fmt: skip
    cov = np.zeros(36)

    def stamp(s: float) -> Any:
        ns = round(s * 1e9)
        return stamp_type(sec=ns // 10**9, nanosec=ns % 10**9)

    def pose(x: float, y: float, yaw: float) -> Any:
        q = geo["Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        return geo["PoseWithCovariance"](
            pose=geo["Pose"](position=geo["Point"](x=x, y=y, z=0.0), orientation=q),
            covariance=cov,
        )

    still = geo["TwistWithCovariance"](
        twist=geo["Twist"](
            linear=geo["Vector3"](x=0.0, y=0.0, z=0.0),
            angular=geo["Vector3"](x=0.0, y=0.0, z=0.0),
        ),
        covariance=cov,
    )
    odometry_type = types[ODOMETRY]
    person, persons = types["spencer_tracking_msgs/msg/TrackedPerson"], types[TRACKED_PERSONS]
    duration = types["builtin_interfaces/msg/Duration"]
    with Writer(p, version=9, storage_plugin=plugin) as writer:
        c_odo = writer.add_connection(odometry_topic, ODOMETRY, typestore=store)
        c_people = writer.add_connection(people_topic, TRACKED_PERSONS, typestore=store)
        for k in range(len(t)):
            msg = odometry_type(
                header=header(stamp=stamp(t[k]), frame_id="odom"),
                child_frame_id="base_link",
                pose=pose(*odo[k]),
                twist=still,
            )
            writer.write(c_odo, round(t[k] * 1e9), store.serialize_cdr(msg, ODOMETRY))
        for when in np.unique(pt):
            rows = np.flatnonzero(pt == when)
            tracks = [
                person(
                    track_id=int(pid[r]),
                    is_occluded=False,
                    is_matched=True,
                    detection_id=int(pid[r]),
                    age=duration(sec=0, nanosec=0),
                    pose=pose(pxy[r, 0], pxy[r, 1], 0.0),
                    twist=still,
                )
                for r in rows
            ]
            msg = persons(header=header(stamp=stamp(when), frame_id="base_link"), tracks=tracks)
            writer.write(c_people, round(when * 1e9), store.serialize_cdr(msg, TRACKED_PERSONS))


__all__ = [
    "ODOMETRY",
    "PEOPLE",
    "TRACKED_PERSONS",
    "BagRecording",
    "read_rosbag",
    "typestore",
    "write_rosbag",
]
