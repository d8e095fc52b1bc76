"""Observations from tracks (interpolated Δt windows) and a robot's local view of them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from crowdmap import InputError, Tracks, local_view, observations_from_tracks
from crowdmap.observations import COLUMNS

T_FIRST = 3.0
VELOCITY = np.array([0.9, -0.6])  # m/s
START = np.array([2.0, 5.0])
SPEED = math.hypot(*VELOCITY)
HEADING = math.atan2(VELOCITY[1], VELOCITY[0])


def walker(
    pid: int = 1,
    n_samples: int = 26,
    sample_dt: float = 0.4,
    t_first: float = T_FIRST,
    start: np.ndarray = START,
    velocity: np.ndarray = VELOCITY,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A pedestrian at constant velocity, sampled every sample_dt (ETH/UCY: 0.4 s)."""
    k = np.arange(n_samples)
    t = t_first + sample_dt * k
    xy = start + np.outer(t - t_first, velocity)
    return np.full(n_samples, pid), t, xy


def tracks_of(*walkers: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Tracks:
    ids, ts, xys = zip(*walkers, strict=True)
    return Tracks.from_unsorted(np.concatenate(ids), np.concatenate(ts), np.concatenate(xys))


def window_starts(obs: np.ndarray, start: np.ndarray = START, t_first: float = T_FIRST):
    """Recover window start times from a constant-velocity walker's start positions."""
    return t_first + (obs[:, 0] - start[0]) / VELOCITY[0]


# ---------------------------------------------------------------- observations_from_tracks


def test_columns():
    assert COLUMNS == ("x", "y", "l", "theta")


def test_interpolated_one_second_windows_from_04s_samples():
    # 26 samples 0.4 s apart cover 10 s: windows start at 3, 4, ..., 12 s.
    obs = observations_from_tracks(tracks_of(walker()), dt=1.0)

    assert obs.shape == (10, 4)
    # Exactly Δt = 1 s per window, not the 1.2 s between the nearest samples.
    np.testing.assert_allclose(obs[:, 2], SPEED * 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(obs[:, 3], HEADING, rtol=0, atol=1e-9)
    # Start positions are interpolated at whole seconds, between samples (e.g. t=4 s lies
    # between the samples at 3.8 s and 4.2 s).
    t0 = T_FIRST + np.arange(10.0)
    expected = START + np.outer(t0 - T_FIRST, VELOCITY)
    np.testing.assert_allclose(obs[:, :2], expected, rtol=0, atol=1e-9)


def test_dt_other_than_one_second():
    obs = observations_from_tracks(tracks_of(walker()), dt=2.5)
    assert obs.shape == (4, 4)  # starts 3, 5.5, 8, 10.5 (ends 13)
    np.testing.assert_allclose(obs[:, 2], SPEED * 2.5, atol=1e-9)
    np.testing.assert_allclose(window_starts(obs), [3.0, 5.5, 8.0, 10.5], atol=1e-9)


def test_heading_west_is_pi_and_angles_are_wrapped():
    west = walker(velocity=np.array([-1.2, 0.0]))
    obs = observations_from_tracks(tracks_of(west))
    assert np.all(obs[:, 3] == np.pi)
    southwest = walker(velocity=np.array([-1.0, -1.0]))
    obs = observations_from_tracks(tracks_of(southwest))
    np.testing.assert_allclose(obs[:, 3], -3 * np.pi / 4, atol=1e-12)
    assert np.all((obs[:, 3] > -np.pi) & (obs[:, 3] <= np.pi))


def test_standing_pedestrian_has_zero_length_and_zero_theta():
    obs = observations_from_tracks(tracks_of(walker(velocity=np.array([0.0, 0.0]))))
    assert obs.shape == (10, 4)
    assert np.all(obs[:, 2] == 0.0) and np.all(obs[:, 3] == 0.0)


def test_ordered_by_track_id_then_start_time():
    a = walker(pid=7)
    b = walker(pid=2, t_first=0.0, n_samples=11)  # 4 s: windows at 0, 1, 2, 3
    obs = observations_from_tracks(tracks_of(a, b))
    assert obs.shape == (4 + 10, 4)
    np.testing.assert_allclose(window_starts(obs[:4], t_first=0.0), [0, 1, 2, 3], atol=1e-9)
    np.testing.assert_allclose(window_starts(obs[4:]), T_FIRST + np.arange(10.0), atol=1e-9)


@pytest.mark.parametrize(("stride", "count"), [(0.5, 19), (0.25, 37), (1.0, 10), (2.0, 5)])
def test_stride_sets_window_count(stride: float, count: int):
    obs = observations_from_tracks(tracks_of(walker()), dt=1.0, stride=stride)
    assert obs.shape == (count, 4)
    np.testing.assert_allclose(window_starts(obs), T_FIRST + stride * np.arange(count), atol=1e-9)
    np.testing.assert_allclose(obs[:, 2], SPEED, atol=1e-9)


def test_stride_smaller_than_dt_overlaps_windows():
    obs = observations_from_tracks(tracks_of(walker()), dt=1.0, stride=0.5)
    starts = window_starts(obs)
    # Consecutive windows overlap by half their length.
    assert np.all(starts[1:] - starts[:-1] == pytest.approx(0.5))
    assert np.all(starts[1:] < starts[:-1] + 1.0)


@pytest.mark.parametrize(
    ("start", "until", "expected"),
    [
        (5.0, 8.0, [5.0, 6.0, 7.0]),  # start inclusive, until exclusive
        (None, 7.5, [3.0, 4.0, 5.0, 6.0, 7.0]),  # the 7 s window ends past `until`: kept
        (9.5, None, [10.0, 11.0, 12.0]),
        (None, None, list(T_FIRST + np.arange(10.0))),
        (20.0, None, []),
        (None, 3.0, []),
    ],
)
def test_start_until_filter_on_window_start(start, until, expected):
    obs = observations_from_tracks(tracks_of(walker()), start=start, until=until)
    assert obs.shape == (len(expected), 4)
    np.testing.assert_allclose(window_starts(obs), expected, atol=1e-9)


def test_start_until_split_partitions_the_windows():
    tracks = tracks_of(walker(), walker(pid=2, t_first=4.3, n_samples=20))
    everything = observations_from_tracks(tracks, stride=0.5)
    before = observations_from_tracks(tracks, stride=0.5, until=8.2)
    after = observations_from_tracks(tracks, stride=0.5, start=8.2)
    assert before.shape[0] + after.shape[0] == everything.shape[0]
    np.testing.assert_array_equal(
        np.sort(np.concatenate((before, after)), axis=0), np.sort(everything, axis=0)
    )


def test_track_shorter_than_dt_gives_no_window():
    short = walker(pid=1, n_samples=3)  # 0.8 s
    single = walker(pid=2, n_samples=1)
    obs = observations_from_tracks(tracks_of(short, single), dt=1.0)
    assert obs.shape == (0, 4)
    # Exactly dt long: one window.
    exact = walker(pid=3, n_samples=3, sample_dt=0.5)
    obs = observations_from_tracks(tracks_of(short, exact), dt=1.0)
    assert obs.shape == (1, 4)
    np.testing.assert_allclose(obs[0, 2], SPEED, atol=1e-9)


def test_empty_tracks_give_empty_observations():
    empty = Tracks(np.empty(0, np.int64), np.empty(0), np.empty((0, 2)))
    assert observations_from_tracks(empty).shape == (0, 4)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -1.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"stride": 0.0}, "stride"),
        ({"stride": -0.5}, "stride"),
        ({"stride": float("inf")}, "stride"),
        ({"until": float("nan")}, "until"),
        ({"start": float("nan")}, "start"),
    ],
)
def test_observations_bad_arguments(kwargs, name):
    with pytest.raises(InputError, match=rf"^{name}:"):
        observations_from_tracks(tracks_of(walker()), **kwargs)


def test_observations_need_tracks_not_an_array():
    with pytest.raises(InputError, match=r"^tracks: expected Tracks .* got ndarray"):
        observations_from_tracks(np.zeros((5, 4)))  # type: ignore[call-overload]


# ---------------------------------------------------------------- local_view

POSE = (1.0, 2.0, np.pi / 2)  # robot at (1, 2) facing north
VIEW_OBS = np.array(
    [
        [1.0, 4.0, 1.0, 0.0],  # seen: start 2 m ahead, end (2, 4)
        [1.0, 6.9, 0.5, np.pi / 2],  # start in range (4.9 m) but end at 5.4 m: not seen
        [1.0, 7.5, 1.0, -np.pi / 2],  # end in range (4.5 m) but start at 5.5 m: not seen
        [4.0, 2.0, 1.0, -3 * np.pi / 4],  # seen: 3 m to the right, heading south-west
        [1.0, 7.0, 0.0, 0.0],  # seen: exactly at the range, standing
        [-10.0, -10.0, 1.0, 1.0],  # far away
    ]
)


def test_local_view_range_filter_requires_both_endpoints():
    seen = local_view(VIEW_OBS, POSE, perception_range=5.0, frame="world")
    np.testing.assert_array_equal(seen, VIEW_OBS[[0, 3, 4]])


def test_local_view_world_frame_is_unchanged_copy():
    obs = VIEW_OBS.copy()
    seen = local_view(obs, POSE, perception_range=100.0, frame="world")
    np.testing.assert_array_equal(seen, obs)
    seen[:] = 0.0
    np.testing.assert_array_equal(obs, VIEW_OBS)


def test_local_view_robot_frame_north_facing():
    seen = local_view(VIEW_OBS, POSE, perception_range=5.0)  # default frame="robot"
    expected = np.array(
        [
            [2.0, 0.0, 1.0, -np.pi / 2],  # straight ahead, moving to the robot's right
            [0.0, -3.0, 1.0, 3 * np.pi / 4],  # on the right; -3pi/4 - pi/2 wraps to 3pi/4
            [5.0, 0.0, 0.0, -np.pi / 2],
        ]
    )
    np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-12)


def test_local_view_robot_frame_generic_rotation():
    pose = (2.0, -1.0, np.pi / 6)
    s3 = math.sqrt(3.0)
    obs = np.array(
        [
            [2.0 + s3, 0.0, 0.5, np.pi / 6],  # 2 m away at 30 deg: straight ahead, same heading
            [1.0, -1.0 + s3, 0.5, np.pi],  # 2 m away at 120 deg: on the left
            [2.0, -1.0, 0.0, -np.pi],  # at the robot
        ]
    )
    seen = local_view(obs, pose, perception_range=3.0, frame="robot")
    expected = np.array(
        [
            [2.0, 0.0, 0.5, 0.0],
            [0.0, 2.0, 0.5, 5 * np.pi / 6],
            [0.0, 0.0, 0.0, np.pi - np.pi / 6],
        ]
    )
    np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-12)
    assert np.all((seen[:, 3] > -np.pi) & (seen[:, 3] <= np.pi))


def test_local_view_robot_frame_inverts_with_robot_to_world():
    from crowdmap.geometry import robot_to_world

    rng = np.random.default_rng(3)
    obs = np.column_stack(
        (rng.uniform(-3, 3, (50, 2)), rng.uniform(0, 1, 50), rng.uniform(-np.pi, np.pi, 50))
    )
    pose = (0.3, -0.2, 2.5)
    world = local_view(obs, pose, perception_range=50.0, frame="world")
    robot = local_view(obs, pose, perception_range=50.0, frame="robot")
    np.testing.assert_allclose(robot_to_world(robot[:, :2], pose), world[:, :2], atol=1e-12)
    np.testing.assert_array_equal(robot[:, 2], world[:, 2])


def test_local_view_empty():
    assert local_view(np.empty((0, 4)), POSE).shape == (0, 4)


@pytest.mark.parametrize(
    ("args", "kwargs", "name"),
    [
        ((np.zeros((3, 3)), POSE), {}, "observations"),
        ((np.zeros(4), POSE), {}, "observations"),
        ((np.array([[0.0, 0.0, np.nan, 0.0]]), POSE), {}, "observations"),
        ((np.array([[0.0, np.inf, 1.0, 0.0]]), POSE), {}, "observations"),
        ((VIEW_OBS, (1.0, 2.0)), {}, "pose"),
        ((VIEW_OBS, np.zeros((1, 3))), {}, "pose"),
        ((VIEW_OBS, (1.0, np.nan, 0.0)), {}, "pose"),
        ((VIEW_OBS, POSE), {"perception_range": -1.0}, "perception_range"),
        ((VIEW_OBS, POSE), {"perception_range": 0.0}, "perception_range"),
        ((VIEW_OBS, POSE), {"perception_range": float("nan")}, "perception_range"),
        ((VIEW_OBS, POSE), {"frame": "map"}, "frame"),
        ((VIEW_OBS, POSE), {"frame": "Robot"}, "frame"),
    ],
)
def test_local_view_bad_arguments(args, kwargs, name):
    with pytest.raises(InputError, match=rf"^{name}:"):
        local_view(*args, **kwargs)


def test_robot_to_world_observations_inverts_the_local_view():
    from crowdmap.observations import robot_to_world_observations

    rng = np.random.default_rng(5)
    world = np.column_stack(
        (rng.uniform(-3, 3, (40, 2)), rng.uniform(0.3, 1.5, 40), rng.uniform(-np.pi, np.pi, 40))
    )
    pose = np.array([0.5, -0.2, 2.5])
    robot = local_view(world, pose, perception_range=50.0, frame="robot")
    back = robot_to_world_observations(robot, pose)
    np.testing.assert_allclose(back, local_view(world, pose, 50.0, frame="world"), atol=1e-12)
    per_row = robot_to_world_observations(robot, np.tile(pose, (len(robot), 1)))
    np.testing.assert_array_equal(per_row, back)
    with pytest.raises(InputError, match="poses"):
        robot_to_world_observations(robot, np.zeros((2, 3)))


def test_wrap_angle_never_returns_minus_pi():
    from crowdmap.geometry import wrap_angle

    edge = np.array([np.nextafter(np.pi, 4.0), -np.pi, np.pi, 3 * np.pi, -3 * np.pi])
    out = wrap_angle(edge)
    assert np.all((out > -np.pi) & (out <= np.pi))


def test_local_observations_refuse_time_going_back_until_reset():
    from crowdmap.observations import LocalObservations

    local = LocalObservations()
    local.add(0.0, [1], [[1.0, 0.0]], [0.0, 0.0, 0.0])
    local.add(1.0, [1], [[2.0, 0.0]], [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="back in time"):
        local.add(0.5, [1], [[2.0, 0.0]], [0.0, 0.0, 0.0])
    local.reset()
    _, obs = local.add(0.0, [1], [[9.0, 0.0]], [0.0, 0.0, 0.0])
    assert obs.shape == (0, 4)  # a new episode starts no window from the old one
    with pytest.raises(InputError, match="odometry"):
        local.add(1.0, [1], [[1.0, 0.0]], [0.0, 0.0])


def test_observations_move_between_robot_frames():
    from crowdmap.observations import robot_to_world_observations, world_to_robot_observations

    rng = np.random.default_rng(8)
    world = np.column_stack(
        (rng.uniform(-3, 3, (30, 2)), rng.uniform(0, 2, 30), rng.uniform(-np.pi, np.pi, 30))
    )
    pose = np.array([1.0, -2.0, 2.9])
    back = robot_to_world_observations(world_to_robot_observations(world, pose), pose)
    np.testing.assert_allclose(back[:, :3], world[:, :3], atol=1e-12)
    np.testing.assert_allclose(np.cos(back[:, 3] - world[:, 3]), 1.0, atol=1e-12)
    with pytest.raises(InputError, match="pose"):
        world_to_robot_observations(world, [0.0, 0.0])
