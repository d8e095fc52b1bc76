"""Simulated sensors: the pedestrian tracker and the wheel odometry, on hand-built cases."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from crowdmap import InputError
from crowdmap.geometry import robot_to_world, world_to_robot, wrap_angle
from crowdmap.sim.sensors import PedestrianTracker, WheelOdometry
from shapely import LineString, Point

ORIGIN = np.array([0.0, 0.0, 0.0])


def exact_tracker(**kwargs) -> PedestrianTracker:
    """A tracker that never misses and adds no noise (occlusion as configured)."""
    return PedestrianTracker(position_noise=0.0, detection_probability=1.0, **kwargs)


def seen(tracker, pose, xy, radius=0.25, segments=None, ids=None):
    xy = np.asarray(xy, dtype=float)
    ids = np.arange(len(xy)) if ids is None else np.asarray(ids)
    out_ids, out_xy = tracker.observe(pose, ids, xy, radius, segments)
    return out_ids.tolist(), out_xy


# ---------------------------------------------------------------------------- tracker


def test_range_is_five_metres_by_default():
    ids, _ = seen(exact_tracker(), ORIGIN, [[4.9, 0.0], [5.1, 0.0], [0.0, -4.9], [-3.6, -3.6]])
    assert ids == [0, 2]  # (-3.6, -3.6) is 5.09 m away


def test_detections_are_in_the_robot_frame():
    # Facing north from (1, 2): north is forward, west is left.
    pose = [1.0, 2.0, math.pi / 2]
    ids, xy = seen(exact_tracker(), pose, [[1.0, 5.0], [0.0, 2.0], [2.0, 3.0]], ids=[7, 3, 9])
    assert ids == [7, 3, 9]
    np.testing.assert_allclose(xy, [[3.0, 0.0], [0.0, 1.0], [1.0, -1.0]], atol=1e-12)
    # Facing south-west (-3pi/4) from the origin: (-1, -1) is straight ahead.
    ids, xy = seen(exact_tracker(), [0.0, 0.0, -3 * math.pi / 4], [[-1.0, -1.0], [1.0, -1.0]])
    np.testing.assert_allclose(xy, [[math.sqrt(2), 0.0], [0.0, math.sqrt(2)]], atol=1e-12)


def test_output_types_and_empty_inputs():
    ids, xy = exact_tracker().observe(ORIGIN, np.array([5], dtype=np.int32), [[1.0, 0.0]], 0.25)
    assert ids.dtype == np.int64 and xy.dtype == np.float64 and xy.shape == (1, 2)
    ids, xy = exact_tracker().observe(ORIGIN, [], np.zeros((0, 2)), 0.25, np.zeros((0, 2, 2)))
    assert ids.shape == (0,) and xy.shape == (0, 2)
    ids, xy = exact_tracker().observe(ORIGIN, [1], [[9.0, 0.0]], 0.25)
    assert ids.shape == (0,) and xy.shape == (0, 2)


def test_a_wall_between_hides_a_wall_beside_does_not():
    person = [[4.0, 0.0]]
    across = [[[2.0, -1.0], [2.0, 1.0]]]
    beside = [[[2.0, 0.5], [2.0, 2.0]]]
    behind = [[[5.0, -1.0], [5.0, 1.0]]]
    along = [[[1.0, 0.0], [3.0, 0.0]]]  # zero thickness, seen edge-on
    tracker = exact_tracker()
    assert seen(tracker, ORIGIN, person, segments=across)[0] == []
    assert seen(tracker, ORIGIN, person, segments=beside)[0] == [0]
    assert seen(tracker, ORIGIN, person, segments=behind)[0] == [0]
    assert seen(tracker, ORIGIN, person, segments=along)[0] == [0]
    assert seen(tracker, ORIGIN, person, segments=beside + across)[0] == []
    assert seen(exact_tracker(occlude_static=False), ORIGIN, person, segments=across)[0] == [0]


def test_a_wall_hides_from_a_moved_robot_too():
    # Same geometry shifted and rotated: the test works in world coordinates.
    pose = [10.0, -3.0, 2.0]
    person = robot_to_world([[4.0, 0.0]], pose)
    wall = robot_to_world([[2.0, -1.0], [2.0, 1.0]], pose)[None]
    assert seen(exact_tracker(), pose, person, segments=wall)[0] == []
    beside = robot_to_world([[2.0, 0.5], [2.0, 2.0]], pose)[None]
    assert seen(exact_tracker(), pose, person, segments=beside)[0] == [0]


def test_a_nearer_person_in_front_hides_the_one_behind():
    tracker = exact_tracker()
    assert seen(tracker, ORIGIN, [[2.0, 0.0], [4.0, 0.0]])[0] == [0]
    assert seen(tracker, ORIGIN, [[4.0, 0.0], [2.0, 0.0]])[0] == [1]  # order does not matter
    # The sight line to (4, 1) passes 0.485 m from (2, 0): clear of a 0.25 m person...
    assert seen(tracker, ORIGIN, [[2.0, 0.0], [4.0, 1.0]])[0] == [0, 1]
    # ...but not of a 0.6 m one; and each person's own radius counts.
    assert seen(tracker, ORIGIN, [[2.0, 0.0], [4.0, 1.0]], radius=[0.6, 0.25])[0] == [0]
    assert seen(tracker, ORIGIN, [[2.0, 0.0], [4.0, 1.0]], radius=[0.25, 0.6])[0] == [0, 1]
    assert seen(exact_tracker(occlude_people=False), ORIGIN, [[2.0, 0.0], [4.0, 0.0]])[0] == [
        0,
        1,
    ]


def test_hidden_people_still_occlude():
    # Person 0 is behind a wall, yet still blocks the view of person 1 behind them.
    wall = [[[1.0, -0.1], [1.0, 0.1]]]
    assert seen(exact_tracker(), ORIGIN, [[2.0, 0.0], [4.0, 0.0]], segments=wall)[0] == []


def test_occlusion_matches_brute_force():
    rng = np.random.default_rng(3)
    pose = np.array([1.0, -2.0, 0.7])
    xy = pose[:2] + rng.uniform(-6, 6, size=(200, 2))
    radius = rng.uniform(0.1, 0.4, size=200)
    starts = pose[:2] + rng.uniform(-7, 7, size=(40, 2))
    segs = np.stack([starts, starts + rng.uniform(-3, 3, size=(40, 2))], axis=1)
    walls = [LineString(s) for s in segs]

    ids, _ = seen(exact_tracker(occlude_people=False), pose, xy, radius, segs)
    d = np.hypot(*(xy - pose[:2]).T)
    expected = [
        i
        for i in range(200)
        if d[i] <= 5.0 and not any(w.intersects(LineString([pose[:2], xy[i]])) for w in walls)
    ]
    assert ids == expected and 0 < len(ids) < (d <= 5).sum()

    ids, _ = seen(exact_tracker(occlude_static=False), pose, xy, radius)
    expected = [
        i
        for i in range(200)
        if d[i] <= 5.0
        and not any(
            d[j] < d[i] and LineString([pose[:2], xy[i]]).distance(Point(xy[j])) < radius[j]
            for j in range(200)
            if j != i
        )
    ]
    assert ids == expected and 0 < len(ids) < (d <= 5).sum()


def test_detection_rate_matches_the_probability():
    p, n = 0.7, 4000
    tracker = PedestrianTracker(position_noise=0.0, detection_probability=p, seed=1)
    hits = sum(len(seen(tracker, ORIGIN, [[1.0, 1.0], [-2.0, 0.5]])[0]) for _ in range(n))
    rate = hits / (2 * n)
    assert abs(rate - p) < 4 * math.sqrt(p * (1 - p) / (2 * n))
    assert seen(PedestrianTracker(detection_probability=0.0), ORIGIN, [[1.0, 0.0]])[0] == []


def test_position_noise_matches_the_std():
    sigma, n = 0.1, 4000
    tracker = PedestrianTracker(position_noise=sigma, detection_probability=1.0, seed=2)
    pose = [3.0, 4.0, 1.0]
    truth = np.array([[5.0, 5.0]])
    xy = np.vstack([seen(tracker, pose, truth)[1] for _ in range(n)])
    err = xy - world_to_robot(truth, pose)
    np.testing.assert_allclose(err.std(axis=0), sigma, rtol=0.1)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=4 * sigma / math.sqrt(n))


def test_seeds_reproduce_and_differ():
    def scans(**seeding):
        tracker = PedestrianTracker(detection_probability=0.8, **seeding)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(20):
            xy = rng.uniform(-5, 5, size=(30, 2))
            out.append(tracker.observe(ORIGIN, np.arange(30), xy, 0.25))
        return out

    def same(a, b):
        return all(
            np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1])
            for x, y in zip(a, b, strict=True)
        )

    assert same(scans(seed=5), scans(seed=5))
    assert same(scans(rng=np.random.default_rng(5)), scans(seed=5))
    assert not same(scans(seed=5), scans(seed=6))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"perception_range": 0.0}, "perception_range"),
        ({"perception_range": float("nan")}, "perception_range"),
        ({"position_noise": -0.1}, "position_noise"),
        ({"detection_probability": 1.5}, "detection_probability"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"seed": 1, "rng": np.random.default_rng(1)}, "seed"),
        ({"rng": 3}, "rng"),
    ],
)
def test_bad_tracker_settings_are_named(kwargs, name):
    with pytest.raises(InputError, match=name):
        PedestrianTracker(**kwargs)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (([0.0, 0.0], [0], [[1.0, 0.0]], 0.25), "robot_pose"),
        (([0.0, 0.0, np.nan], [0], [[1.0, 0.0]], 0.25), "robot_pose"),
        ((ORIGIN, [0], [1.0, 0.0], 0.25), "xy"),
        ((ORIGIN, [0], [[1.0, np.inf]], 0.25), "xy"),
        ((ORIGIN, [0, 1], [[1.0, 0.0]], 0.25), "ids"),
        ((ORIGIN, [0.0], [[1.0, 0.0]], 0.25), "ids"),
        ((ORIGIN, [4, 4], [[1.0, 0.0], [2.0, 0.0]], 0.25), "ids"),
        ((ORIGIN, [0], [[1.0, 0.0]], -0.25), "radius"),
        ((ORIGIN, [0], [[1.0, 0.0]], [0.25, 0.25]), "radius"),
        ((ORIGIN, [0], [[1.0, 0.0]], 0.25, [[0.0, 1.0], [1.0, 1.0]]), "segments"),
        ((ORIGIN, [0], [[1.0, 0.0]], 0.25, [[[0.0, 1.0, 2.0], [1.0, 1.0, 2.0]]]), "segments"),
    ],
)
def test_bad_observe_inputs_are_named(args, name):
    with pytest.raises(InputError, match=name):
        exact_tracker().observe(*args)


# ---------------------------------------------------------------------------- odometry


def wiggly_path(n: int = 50) -> np.ndarray:
    """True poses (n, 3) driving a curvy path with a reversal and in-place turns."""
    rng = np.random.default_rng(11)
    poses = [np.array([4.0, -2.0, 2.5])]
    for k in range(n - 1):
        x, y, th = poses[-1]
        step = 0.0 if k % 10 == 9 else rng.uniform(-0.2, 0.5)  # some in place, some backward
        th2 = th + rng.uniform(-0.4, 0.4)
        mid = th + (th2 - th) / 2
        poses.append(np.array([x + step * math.cos(mid), y + step * math.sin(mid), th2]))
    return np.array(poses)


def test_noise_free_odometry_is_the_true_path_in_its_own_frame():
    true = wiggly_path()
    start = np.array([-1.0, 3.0, -0.5])
    odom = WheelOdometry(0.0, 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(odom.reset(start), start)
    poses = [odom.pose] + [odom.update(a, b) for a, b in pairwise(true)]
    # The odometry frame maps true[0] onto start.
    expected_xy = robot_to_world(world_to_robot(true[:, :2], true[0]), start)
    expected_th = wrap_angle(start[2] + true[:, 2] - true[0, 2])
    poses = np.array(poses)
    np.testing.assert_allclose(poses[:, :2], expected_xy, atol=1e-9)
    np.testing.assert_allclose(wrap_angle(poses[:, 2] - expected_th), 0.0, atol=1e-9)
    np.testing.assert_array_equal(odom.pose, poses[-1])


def test_increment_round_trips():
    rng = np.random.default_rng(4)
    for _ in range(200):
        a = np.r_[rng.uniform(-10, 10, 2), rng.uniform(-math.pi, math.pi)]
        b = np.r_[rng.uniform(-10, 10, 2), rng.uniform(-math.pi, math.pi)]
        rot1, trans, rot2 = WheelOdometry.increment(a, b)
        assert trans >= 0 and -math.pi < rot1 <= math.pi and -math.pi < rot2 <= math.pi
        back = WheelOdometry.apply_increment(a, rot1, trans, rot2)
        np.testing.assert_allclose(back[:2], b[:2], atol=1e-9)
        assert abs(wrap_angle(back[2] - b[2])) < 1e-9
    # Hand-computed: from (1, 1) facing east to (1, 3) facing west.
    rot1, trans, rot2 = WheelOdometry.increment([1.0, 1.0, 0.0], [1.0, 3.0, math.pi])
    assert (rot1, trans, rot2) == pytest.approx((math.pi / 2, 2.0, math.pi / 2))
    assert WheelOdometry.increment([1.0, 1.0, 0.3], [1.0, 1.0, 0.5]) == pytest.approx(
        (0.0, 0.0, 0.2)
    )


def single_step_errors(odom, start_true, end_true, n=4000):
    """Odometry pose minus true pose after one step, n times (odometry frame = true frame)."""
    errs = np.empty((n, 3))
    for k in range(n):
        odom.reset(start_true)
        p = odom.update(start_true, end_true)
        errs[k] = [p[0] - end_true[0], p[1] - end_true[1], wrap_angle(p[2] - end_true[2])]
    return errs


def test_translation_noise_from_translation_is_sqrt_alpha3_per_metre():
    alpha3 = 0.2
    odom = WheelOdometry(alpha1=0.0, alpha2=0.0, alpha3=alpha3, alpha4=0.0, seed=1)
    errs = single_step_errors(odom, np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert errs[:, 0].std() == pytest.approx(math.sqrt(alpha3) * 1.0, rel=0.1)
    np.testing.assert_array_equal(errs[:, 1:], 0.0)  # no rotation noise at all


def test_rotation_noise_from_rotation_is_sqrt_alpha1_per_radian():
    alpha1, turn = 0.2, 0.5
    odom = WheelOdometry(alpha1=alpha1, alpha2=0.0, alpha3=0.0, alpha4=0.0, seed=2)
    errs = single_step_errors(odom, np.array([2.0, 1.0, 0.3]), np.array([2.0, 1.0, 0.3 + turn]))
    assert errs[:, 2].std() == pytest.approx(math.sqrt(alpha1) * turn, rel=0.1)
    np.testing.assert_array_equal(errs[:, :2], 0.0)


def test_cross_terms_alpha2_and_alpha4():
    # alpha2: a 1 m straight step gets rotation noise sqrt(alpha2) in rot1 and in rot2.
    odom = WheelOdometry(alpha1=0.0, alpha2=0.05, alpha3=0.0, alpha4=0.0, seed=3)
    errs = single_step_errors(odom, np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert errs[:, 2].std() == pytest.approx(math.sqrt(2 * 0.05), rel=0.1)
    # alpha4: a 0.5 rad turn in place gets translation noise sqrt(alpha4) * 0.5.
    odom = WheelOdometry(alpha1=0.0, alpha2=0.0, alpha3=0.0, alpha4=0.2, seed=4)
    errs = single_step_errors(odom, np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.5]))
    assert np.hypot(errs[:, 0], errs[:, 1]).std() > 0
    assert np.sqrt((errs[:, :2] ** 2).sum(axis=1).mean()) == pytest.approx(
        math.sqrt(0.2) * 0.5, rel=0.1
    )
    np.testing.assert_array_equal(errs[:, 2], 0.0)


def test_backward_driving_is_as_quiet_as_forward():
    # rot1 = rot2 = pi when reversing: folded, they add no rotation-from-rotation noise.
    odom = WheelOdometry(alpha1=0.2, alpha2=0.0, alpha3=0.0, alpha4=0.0, seed=5)
    errs = single_step_errors(odom, np.array([0.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), n=50)
    np.testing.assert_allclose(errs, 0.0, atol=1e-12)


def test_drift_grows_with_distance():
    step = (np.array([0.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.0]))

    def final_errors(n_steps: int, n_runs: int = 150) -> np.ndarray:
        odom = WheelOdometry(seed=6)  # nav2's defaults, 0.2 each
        out = np.empty(n_runs)
        for k in range(n_runs):
            odom.reset()
            for _ in range(n_steps):
                odom.update(*step)  # the odometry integrates 0.1 m forward steps
            out[k] = np.hypot(odom.pose[0] - 0.1 * n_steps, odom.pose[1])
        return out

    assert final_errors(100).std() > 2 * final_errors(10).std()


def test_odometry_seeds_reproduce_and_differ():
    true = wiggly_path(30)

    def run(**seeding):
        odom = WheelOdometry(**seeding)
        return np.array([odom.update(a, b) for a, b in pairwise(true)])

    np.testing.assert_array_equal(run(seed=7), run(seed=7))
    np.testing.assert_array_equal(run(rng=np.random.default_rng(7)), run(seed=7))
    assert not np.array_equal(run(seed=7), run(seed=8))
    odom = WheelOdometry(seed=7)
    first = [odom.update(a, b) for a, b in pairwise(true)]
    odom.reset(seed=7)
    np.testing.assert_array_equal([odom.update(a, b) for a, b in pairwise(true)], first)


def test_bad_odometry_inputs_are_named():
    for name in ("alpha1", "alpha2", "alpha3", "alpha4"):
        with pytest.raises(InputError, match=name):
            WheelOdometry(**{name: -0.1})
    odom = WheelOdometry()
    with pytest.raises(InputError, match="pose"):
        odom.reset([0.0, 0.0])
    with pytest.raises(InputError, match="true_pose_prev"):
        odom.update([0.0, 0.0, np.nan], [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="true_pose"):
        odom.update([0.0, 0.0, 0.0], [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="trans"):
        WheelOdometry.apply_increment([0.0, 0.0, 0.0], 0.0, float("inf"), 0.0)
    with pytest.raises(InputError, match="pose_b"):
        WheelOdometry.increment([0.0, 0.0, 0.0], "here")
