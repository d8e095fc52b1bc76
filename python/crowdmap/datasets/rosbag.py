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

People are returned in the odometry frame (the odometry's ``header.frame_id``). Trackers
publish them there, in the robot's frame (the odometry's ``child_frame_id``, ``base_link``)
or in a sensor's frame; each message is moved into the odometry frame through tf
(every ``tf2_msgs/msg/TFMessage`` topic, those ending in ``tf_static`` as static;
`crowdmap.datasets.tf`) at its time, with the odometry topic
as the robot's own edge (it replaces tf's copy of that edge). People at a time or in a
frame tf cannot place are refused, naming the frame. A bag without odometry is read in the
topmost frame above its people's in tf, which must be a fixed frame (not ``base_link`` or
``base_footprint``). Times are the bag's receive times, in seconds from the first people or
odometry message read (whose receive time, in the bag's clock, is the tracks'
`Tracks.clock`); tf transforms are placed at their messages' receive times too.
Positions are taken in 3-D through tf and kept in x, y.

`write_rosbag` writes the same message types (people as ``TrackedPersons`` in the robot
frame, as a tracker on the robot would; ``/tf`` from ``odom`` to ``base_link``; the true
pose on ``/ground_truth`` if given), so a crowdmap run opens in ROS tools (``crowdmap
simulate --rosbag OUT``) and can be localized again (``crowdmap replay-localize BAG
--format rosbag``).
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
from crowdmap.datasets.tf import TransformError, TransformTree
from crowdmap.errors import InputError, file_error
from crowdmap.tracks import Tracks

PEOPLE = "people_msgs/msg/People"
TRACKED_PERSONS = "spencer_tracking_msgs/msg/TrackedPersons"
ODOMETRY = "nav_msgs/msg/Odometry"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
TF = "tf2_msgs/msg/TFMessage"
#: Where a bag has several topics of a kind, these names are taken (first found): the
#: leg_detector's and spencer's people, the usual odometry.
DEFAULT_TOPICS = {
    "people": ("/people", "/spencer/perception/tracked_persons", "/tracked_persons"),
    "odometry": ("/odom",),
}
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
        The people in `frame`, times s from the first message.
    odometry : (T, 4)
        [t s, x m, y m, yaw rad] of the robot in the odometry frame (empty without an
        odometry topic).
    frame
        The frame of the people: the one asked for, else the odometry frame, else the
        topmost frame above the people's in tf.
    scan_time : (S,)
        Times of the laser scans, s (empty without a scan topic).
    scans : (S, B)
        Their ranges, m (NaN where a beam returned nothing finite), in the scanner's frame.
    scan_angles : (B,)
        The beams' angles in the scanner's frame, rad (the first scan's; every scan must
        have as many beams).
    truth : (G, 4)
        [t s, x m, y m, yaw rad] from the ground-truth topic, if one was named (a
        simulator's or motion capture's pose of the robot, in its own frame); else empty.
    """

    tracks: Tracks
    odometry: NDArray[np.float64]
    frame: str
    scan_time: NDArray[np.float64]
    scans: NDArray[np.float64]
    scan_angles: NDArray[np.float64]
    truth: NDArray[np.float64]
    odometry_frame: str = ""


def read_rosbag(
    path: str | PathLike[str],
    people_topic: str | None = None,
    odometry_topic: str | None = None,
    scan_topic: str | None = None,
    truth_topic: str | None = None,
    frame: str | None = None,
) -> BagRecording:
    """Read tracked people and odometry from a ROS 2 bag (see the module docstring).

    Parameters
    ----------
    path
        The bag: its folder, or an ``.mcap`` file.
    people_topic, odometry_topic, scan_topic
        The topics; None takes the bag's only topic of a people type (`PEOPLE` or
        `TRACKED_PERSONS`), its only `ODOMETRY` topic (none is fine when the people
        are in a fixed frame) and its only `LASER_SCAN` topic (none is fine). Where a bag
        has several, the common trackers' and drivers' names are taken if present
        (`DEFAULT_TOPICS`).
    truth_topic
        An `ODOMETRY` topic with the robot's true pose (a simulator's or motion
        capture's), read into `BagRecording.truth`; None reads none.
    frame
        The frame to return the people in (a fixed frame tf connects to theirs, such as
        ``map``); None: the odometry frame, or without odometry the topmost frame above
        the people's.

    Raises
    ------
    InputError
        Naming the bag, for a missing or unreadable bag, a topic it does not have (with
        the topics it has), a topic of another type, people in a frame tf cannot place at
        their time, or a message with a non-finite position.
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
        truth = _topic(p, topics, truth_topic, (ODOMETRY,), "truth") if truth_topic else None
        tf = {t for t, m in topics.items() if m == TF}
        wanted = [c for c in reader.connections if c.topic in {people, odom, scan, truth} | tf]
        scan_rows: list[tuple[float, NDArray[np.float64]]] = []
        angles: NDArray[np.float64] | None = None
        odo_rows: list[tuple[float, float, float, float]] = []
        truth_rows: list[tuple[float, float, float, float]] = []
        odo_frames: tuple[str, str] | None = None
        transforms: list[tuple[str, str, float, Any, bool]] = []
        groups: list[tuple[float, str, list[tuple[str, float, float, float]]]] = []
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
            elif conn.topic in (odom, truth):
                pos = msg.pose.pose.position
                row = (t, pos.x, pos.y, _yaw(msg.pose.pose.orientation))
                (odo_rows if conn.topic == odom else truth_rows).append(row)
                if conn.topic == odom:
                    odo_frames = (msg.header.frame_id, msg.child_frame_id)
            elif conn.topic in tf:
                static = conn.topic.endswith("tf_static")
                for x in msg.transforms:
                    transforms.append((x.header.frame_id, x.child_frame_id, t, x.transform, static))
            elif conn.msgtype == PEOPLE:
                items = [
                    (str(x.name), x.position.x, x.position.y, x.position.z) for x in msg.people
                ]
                groups.append((t, msg.header.frame_id, items))
            else:
                items = [
                    (str(x.track_id), *(getattr(x.pose.pose.position, k) for k in "xyz"))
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
    tree = _tree(p, transforms, t0, odometry, odo_frames)
    target = frame or (odo_frames[0] if odo_frames else tree.root(groups[0][1]))
    if target in ROBOT_FRAMES:
        raise file_error(
            p,
            None,
            f"{people}: people in the robot frame {target!r} need an odometry topic or a "
            "tf transform to a fixed frame to be placed",
        )
    beams = 0 if angles is None else angles.size
    return BagRecording(
        _tracks(p, people, groups, t0, tree, target),
        odometry,
        target,
        np.array([t - t0 for t, _ in scan_rows], dtype=np.float64),
        np.array([r for _, r in scan_rows]) if scan_rows else np.zeros((0, beams)),
        np.zeros(0) if angles is None else angles,
        np.array(truth_rows, dtype=np.float64).reshape(-1, 4) - [t0, 0.0, 0.0, 0.0],
        odo_frames[0] if odo_frames else "",
    )


def _yaw(q: Any) -> float:
    """The yaw (rad) of a ``geometry_msgs/Quaternion``: rotation about z, roll and pitch aside."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _tree(
    p: Path,
    transforms: list[tuple[str, str, float, Any, bool]],
    t0: float,
    odometry: NDArray[np.float64],
    frames: tuple[str, str] | None,
) -> TransformTree:
    """The frames of the bag's tf messages, with the odometry as the robot's own edge."""
    tree = TransformTree()
    try:
        if frames is not None:
            for t, x, y, yaw in odometry:
                rot = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
                tree.add(frames[0], frames[1], t, (x, y, 0.0), rot)
        for parent, child, t, tr, static in transforms:
            if frames is not None and child == frames[1]:
                continue  # the odometry topic places the robot; its tf copy would be a second
            q, v = tr.rotation, tr.translation
            tree.add(parent, child, t - t0, (v.x, v.y, v.z), (q.x, q.y, q.z, q.w), static)
    except TransformError as exc:
        raise file_error(p, None, f"tf: {exc}") from None
    return tree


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
    usual = [t for t in DEFAULT_TOPICS.get(what, ()) if t in found]
    if usual:
        return usual[0]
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
    groups: list[tuple[float, str, list[tuple[str, float, float, float]]]],
    t0: float,
    tree: TransformTree,
    target: str,
) -> Tracks:
    """The people of every message as Tracks in the `target` frame."""
    names: dict[str, int] = {}
    ids: list[int] = []
    ts: list[float] = []
    xys: list[NDArray[np.float64]] = []
    for t, frame, items in groups:
        if not items:
            continue
        xyz = np.array([(x, y, z) for _, x, y, z in items], dtype=np.float64)
        if not np.all(np.isfinite(xyz)):
            raise file_error(p, None, f"{topic}: a person's position is not finite at {t - t0:g} s")
        if frame != target:
            try:
                xyz = tree.transform(target, frame, t - t0, xyz)
            except TransformError as exc:
                raise file_error(
                    p,
                    None,
                    f"{topic}: people in frame {frame!r} at {t - t0:g} s cannot be placed in "
                    f"{target!r}: {exc} (tf frames: {', '.join(tree.frames) or 'none'})",
                ) from None
        ids.extend(names.setdefault(n, len(names)) for n, *_ in items)
        ts.extend([t - t0] * len(items))
        xys.append(xyz[:, :2])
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
    return Tracks(pid, pt, pxy, source=str(p), clock=t0)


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
    truth: ArrayLike | None = None,
    truth_topic: str = "/ground_truth",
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
    people_topic, odometry_topic
        Their topics; the odometry is also written to ``/tf``.
    truth : (T, 3), optional
        The robot's true pose (x m, y m, yaw rad) at each time, as ``nav_msgs/msg/Odometry``
        from ``map`` to ``base_link`` on `truth_topic`.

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
    true = None if truth is None else np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    if len(t) != len(odo) or not (len(pt) == len(pid) == len(pxy)):
        raise InputError("write_rosbag: time/odometry and the people arrays need equal lengths")
    if true is not None and len(true) != len(t):
        raise InputError("write_rosbag: truth needs one pose per time")
    store = typestore()
    topics = (people_topic, odometry_topic, truth_topic)
    # written in a temporary folder beside, moved to `p` when complete: a failure leaves
    # no half-written bag (and no folder that would block the next try)
    p.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(dir=p.parent, prefix=f".{p.name}."))
    try:
        people = (pt, pid, pxy)
        _write_messages(scratch / p.name, plugins[storage], store, t, odo, true, people, topics)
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
    true: NDArray[np.float64] | None,
    people: tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]],
    topics: tuple[str, str, str],
) -> None:
    """The messages of `write_rosbag` into a new bag at `p`."""
    from rosbags.rosbag2 import Writer

    pt, pid, pxy = people
    people_topic, odometry_topic, truth_topic = topics
    types = store.types
    header, stamp_type = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    geo = {k: types[f"geometry_msgs/msg/{k}"] for k in (
        "Point", "Quaternion", "Pose", "PoseWithCovariance", "Vector3", "Twist",
        "TwistWithCovariance", "Transform", "TransformStamped",
    )}  # fmt: skip
    cov = np.zeros(36)

    def stamp(s: float) -> Any:
        ns = round(s * 1e9)
        return stamp_type(sec=ns // 10**9, nanosec=ns % 10**9)

    def quaternion(yaw: float) -> Any:
        return geo["Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

    def pose(x: float, y: float, yaw: float) -> Any:
        return geo["PoseWithCovariance"](
            pose=geo["Pose"](position=geo["Point"](x=x, y=y, z=0.0), orientation=quaternion(yaw)),
            covariance=cov,
        )

    def transform(s: float, x: float, y: float, yaw: float) -> Any:
        return types[TF](
            transforms=[
                geo["TransformStamped"](
                    header=header(stamp=stamp(s), frame_id="odom"),
                    child_frame_id="base_link",
                    transform=geo["Transform"](
                        translation=geo["Vector3"](x=x, y=y, z=0.0), rotation=quaternion(yaw)
                    ),
                )
            ]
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
        c_tf = writer.add_connection("/tf", TF, typestore=store)
        c_people = writer.add_connection(people_topic, TRACKED_PERSONS, typestore=store)
        c_truth = (
            None if true is None else writer.add_connection(truth_topic, ODOMETRY, typestore=store)
        )

        def odometry(when: float, frame: str, xyyaw: NDArray[np.float64]) -> bytes:
            msg = odometry_type(
                header=header(stamp=stamp(when), frame_id=frame),
                child_frame_id="base_link",
                pose=pose(*xyyaw),
                twist=still,
            )
            return bytes(store.serialize_cdr(msg, ODOMETRY))

        for k in range(len(t)):
            ns = round(t[k] * 1e9)
            writer.write(c_odo, ns, odometry(t[k], "odom", odo[k]))
            writer.write(c_tf, ns, store.serialize_cdr(transform(t[k], *odo[k]), TF))
            if c_truth is not None and true is not None:
                writer.write(c_truth, ns, odometry(t[k], "map", true[k]))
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
    "DEFAULT_TOPICS",
    "LASER_SCAN",
    "ODOMETRY",
    "PEOPLE",
    "TF",
    "TRACKED_PERSONS",
    "BagRecording",
    "read_rosbag",
    "typestore",
    "write_rosbag",
]
