"""The people-aware lidar likelihood field: tracked people, beam skipping, the kernel."""

from __future__ import annotations

import numpy as np
import pytest
from crowdmap import InputError
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.sim.episode import CrowdEpisode, Observation, Truth
from crowdmap.sim.occupancy import occupancy_grid
from crowdmap.sim.scene import Scene, parse_scene
from scipy import ndimage

# tests/test_localization.py's room, with its one pedestrian standing 2 m ahead of the robot
# (a loop of 1 cm keeps them in place); nothing else in the room is off the map.
ROOM_WITH_PERSON_AHEAD = """
name: room
bounds: [0, 0, 12, 8]
walls:
  - [[0, 0], [12, 0], [12, 8], [0, 8], [0, 0]]
obstacles:
  - {name: pillar, circle: {center: [8, 5], radius: 0.5}}
  - {name: box, polygon: [[2, 5], [3, 5], [3, 6.5], [2, 6.5], [2, 5]]}
pedestrians:
  - name: ahead
    count: 1
    route: {loop: [[6.8, 3.8], [6.81, 3.8]], width: 0}
robot:
  starts: [[5, 3, 0.4]]
"""


@pytest.fixture(scope="module")
def room() -> tuple[Scene, CrowdEpisode, Observation, Truth]:
    """The scene, its episode and the first readings and truth (seed 0)."""
    scene = parse_scene(ROOM_WITH_PERSON_AHEAD, "room.yaml")
    episode = CrowdEpisode(scene)
    obs, truth = episode.reset(seed=0)
    return scene, episode, obs, truth


def model_of(
    room: tuple[Scene, CrowdEpisode, Observation, Truth], **options
) -> LikelihoodFieldModel:
    scene, episode, _, _ = room
    grid, occupied = occupancy_grid(scene)
    return LikelihoodFieldModel(grid, occupied, episode.lidar_angles, **options)


def beams_ending_on_people(
    model: LikelihoodFieldModel, ranges: np.ndarray, pose: np.ndarray, xy: np.ndarray, radius: float
) -> np.ndarray:
    """(n_beams,) bool: the model's beams whose true ray meets a person's disc first, at
    (within 0.1 m of lidar noise) the measured range."""
    r = ranges[model.beams]
    heading = pose[2] + model.beam_angles
    u = np.column_stack((np.cos(heading), np.sin(heading)))
    rel = xy[None, :, :] - pose[None, None, :2]  # (1, M, 2)
    along = np.einsum("bk,bmk->bm", u, np.broadcast_to(rel, (len(u), *rel.shape[1:])))
    miss2 = np.sum(rel**2, axis=2) - along**2
    hit = (along > 0) & (miss2 < radius**2)
    t = along - np.sqrt(np.where(hit, radius**2 - miss2, 0.0))
    return np.any(hit & (np.abs(t - r[:, None]) < 0.1), axis=1)


# ---------------------------------------------------------------- tracked people


def test_a_tracked_person_ahead_removes_exactly_the_beams_ending_on_them(room):
    _, episode, obs, truth = room
    assert len(obs.track_xy) == 1  # the tracker sees them
    model = model_of(room)
    person = beams_ending_on_people(
        model, obs.lidar, truth.robot_pose, truth.xy, float(episode.crowd.walkers.radius[0])
    )
    assert person.sum() == 3  # 6-degree beams over a 0.5 m wide person 2 m away
    used = model.usable_beams(obs.lidar, obs.track_xy)
    assert np.array_equal(used, ~person)
    assert model.usable_beams(obs.lidar).all()  # nothing at maximum range in the room
    # beam skipping at the truth keeps the rest: they all end on the map
    assert np.array_equal(model.usable_beams(obs.lidar, obs.track_xy, truth.robot_pose[None]), used)

    shifts = np.array([[0, 0, 0], [0.3, 0, 0], [0, -0.3, 0], [0, 0, 0.1], [1, 1, 0.5]])
    poses = truth.robot_pose + shifts
    for skip in (True, False):
        m = model_of(room, beam_skip=skip)
        ll = m.log_likelihood(poses, obs.lidar, obs.track_xy)
        assert int(np.argmax(ll)) == 0 and ll[0] > ll[1] + 2.0
    # scored as walls the person's beams cost the truth: they end 1.2 m from the pillar
    plain = model_of(room, beam_skip=False)
    with_person = plain.log_likelihood(poses[:1], obs.lidar)[0]
    without = plain.log_likelihood(poses[:1], obs.lidar, obs.track_xy)[0]
    assert with_person < without - 3 * 2.0


def test_people_margin_and_beams_passing_through_a_person():
    # an empty 10 m square: one beam ahead ending at 3 m, a person on it at 2 m
    from crowdmap import Grid

    grid = Grid(origin=(-5.0, -5.0), resolution=0.1, shape=(100, 100))
    occupied = np.zeros(grid.shape, dtype=bool)
    occupied[0, :] = True
    model = LikelihoodFieldModel(grid, occupied, [0.0, np.pi / 2], max_beams=2)
    scan = np.array([3.0, 4.0])
    # passing through the person's disc and ending 1 m behind them: kept
    assert model.usable_beams(scan, [[2.0, 0.0]]).tolist() == [True, True]
    # ending within the margin of a person: left out, at the margin inclusive
    assert model.usable_beams(scan, [[3.3, 0.2]]).tolist() == [False, True]
    assert model.usable_beams(scan, [[3.5, 0.0]]).tolist() == [False, True]
    assert model.usable_beams(scan, [[3.5001, 0.0]]).tolist() == [True, True]
    zero = LikelihoodFieldModel(grid, occupied, [0.0, np.pi / 2], max_beams=2, people_margin=0)
    assert zero.usable_beams(scan, [[3.3, 0.2]]).tolist() == [True, True]
    # everyone on every beam: no beam left, neutral zeros, never NaN
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    ll = model.log_likelihood(poses, scan, [[3.0, 0.0], [0.0, 4.0]])
    assert np.array_equal(ll, np.zeros(2))
    assert np.array_equal(model.log_likelihood(poses, [10.0, 10.0]), np.zeros(2))
    assert model.log_likelihood(poses, scan, np.zeros((0, 2))).shape == (2,)


# ---------------------------------------------------------------- beam skipping


def test_beam_skipping_drops_an_untracked_person_and_falls_back_when_lost(room):
    _, _, obs, truth = room
    model = model_of(room)
    rng = np.random.default_rng(1)
    cloud = truth.robot_pose + rng.normal(0, [0.05, 0.05, 0.02], (500, 3))
    # without the track the person's beams end 1.2 m from any obstacle for every particle
    tracked = model.usable_beams(obs.lidar, obs.track_xy)
    assert np.array_equal(model.usable_beams(obs.lidar, poses=cloud), tracked)
    # so beam skipping scores the cloud as if the tracker had seen the person
    plain = model_of(room, beam_skip=False)
    assert np.array_equal(
        model.log_likelihood(cloud, obs.lidar), plain.log_likelihood(cloud, obs.lidar, obs.track_xy)
    )

    # particles all over the room agree on no beam: over 90% would be skipped, so all are used
    spread = rng.uniform([0.5, 0.5, -np.pi], [11.5, 7.5, np.pi], (500, 3))
    assert model.usable_beams(obs.lidar, poses=spread).all()
    assert np.array_equal(
        model.log_likelihood(spread, obs.lidar), plain.log_likelihood(spread, obs.lidar)
    )
    # without the fallback every beam goes, and the update is neutral
    strict = model_of(room, beam_skip_error_threshold=1.0)
    assert not strict.usable_beams(obs.lidar, poses=spread).any()
    assert np.array_equal(strict.log_likelihood(spread, obs.lidar), np.zeros(500))
    # a fallback at 0: any skipped beam brings all back
    eager = model_of(room, beam_skip_error_threshold=0.0)
    assert eager.usable_beams(obs.lidar, poses=cloud).all()
    # without poses usable_beams cannot know the skipped beams
    assert model.usable_beams(obs.lidar).all()


def reference(
    model: LikelihoodFieldModel,
    occupied: np.ndarray,
    poses: np.ndarray,
    scan: np.ndarray,
    people: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The model in numpy, from its definition: (log-likelihoods (P,), used beams)."""
    r, a = scan[model.beams], model.beam_angles
    used = r < model.max_range - 1e-6
    ends = r[:, None] * np.column_stack((np.cos(a), np.sin(a)))
    gap = np.hypot(ends[:, None, 0] - people[None, :, 0], ends[:, None, 1] - people[None, :, 1])
    used &= ~np.any(gap <= model.people_margin, axis=1)
    r, a = r[used], a[used]
    heading = poses[:, 2:3] + a
    x = poses[:, 0:1] + r * np.cos(heading)
    y = poses[:, 1:2] + r * np.sin(heading)
    rows, cols, inside = model.grid.cell_of(np.column_stack((x.ravel(), y.ravel())))
    d = np.where(inside, model.distance[rows, cols], model.max_distance).reshape(len(poses), -1)
    # distances to the obstacles' surface: occupied cells with a free 4-neighbour
    surface = occupied & ~ndimage.binary_erosion(occupied, border_value=1)
    raw = ndimage.distance_transform_edt(~surface) * model.grid.resolution
    near = (inside & (raw[rows, cols] < model.beam_skip_distance)).reshape(len(poses), -1)
    kept = near.sum(axis=0) >= model.beam_skip_threshold * len(poses)
    if np.sum(~kept) > model.beam_skip_error_threshold * kept.size:
        kept[:] = True
    like = model.z_hit * np.exp(-(d**2) / (2 * model.sigma_hit**2)) + model.z_rand / model.max_range
    # summed along C-contiguous rows (numpy's pairwise sum; a[:, mask] may be F-ordered)
    ll = np.ascontiguousarray(np.log(like)[:, kept]).sum(axis=1)
    used[np.flatnonzero(used)[~kept]] = False
    return ll, used


def ray_cast(grid, occupied: np.ndarray, pose: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Ranges (B,) m from `pose` to the first occupied (or off-grid) cell, 10 m at most."""
    t = np.arange(0.0, 10.0, grid.resolution / 4)
    h = pose[2] + angles
    x = pose[0] + t[None, :] * np.cos(h)[:, None]
    y = pose[1] + t[None, :] * np.sin(h)[:, None]
    rows, cols, inside = grid.cell_of(np.column_stack((x.ravel(), y.ravel())))
    hit = (~inside | occupied[rows, cols]).reshape(x.shape)
    return np.where(hit.any(axis=1), t[np.argmax(hit, axis=1)], 10.0)


@pytest.fixture(scope="module")
def canteen_case():
    """Map, 3,000 poses, a scan and tracked people for the kernel test (seed 4).

    Two thirds of the poses are a cloud around (3, 3, 0) in the canteen, the rest anywhere,
    some off the map. The scan is the cloud centre's, with 12 of the model's beams cut
    short at 1-2 m by people, 4 of whom the tracker reports; some beams reach 10 m.
    """
    from crowdmap.sim.scene import load_scene

    grid, occupied = occupancy_grid(load_scene("canteen"))
    angles = -np.pi + 2 * np.pi * np.arange(360) / 360
    rng = np.random.default_rng(4)
    centre = np.array([3.0, 3.0, 0.0])
    cloud = rng.normal(centre, [0.2, 0.2, 0.05], (2000, 3))
    anywhere = rng.uniform([-5, -5, -4], [105, 30, 4], (1000, 3))
    poses = np.vstack((cloud, anywhere))
    scan = ray_cast(grid, occupied, centre, angles) + rng.normal(0, 0.02, 360)
    scan = np.minimum(scan, 10.0)
    short = rng.choice(np.flatnonzero(scan[::6] < 9.0), 12, replace=False) * 6
    scan[short] = rng.uniform(1.0, 2.0, 12)
    ends = scan[short, None] * np.column_stack((np.cos(angles[short]), np.sin(angles[short])))
    people = ends[:4] * (1 + 0.25 / scan[short[:4], None])  # centres behind the surface
    return grid, occupied, angles, poses, scan, people


@pytest.mark.parametrize(
    "threshold, error_threshold, outcome",
    [
        (0.3, 0.9, "skips"),
        (0.6, 0.9, "skips"),
        (0.6, 0.2, "falls back"),
        (0.0, 0.9, "keeps all"),
        (1.0, 1.0, "skips all"),
    ],
)
def test_kernel_equals_the_numpy_reference_with_people_and_skipping(
    canteen_case, threshold, error_threshold, outcome
):
    grid, occupied, angles, poses, scan, people = canteen_case
    model = LikelihoodFieldModel(
        grid,
        occupied,
        angles,
        beam_skip_threshold=threshold,
        beam_skip_error_threshold=error_threshold,
    )
    expect_ll, expect_used = reference(model, occupied, poses, scan, people)
    got = model.log_likelihood(poses, scan, people)
    used = model.usable_beams(scan, people, poses)
    assert np.array_equal(used, expect_used)
    # the case exercises what it says: 4 beams left out for tracked people, then skipping
    before = model.usable_beams(scan, people)
    assert np.sum(model.usable_beams(scan) & ~before) == 4
    n, n_before = int(used.sum()), int(before.sum())
    if outcome == "skips":
        assert 0 < n <= n_before - 8  # at least the 8 untracked people's beams
    elif outcome == "falls back":
        strict = LikelihoodFieldModel(
            grid, occupied, angles, beam_skip_threshold=threshold, beam_skip_error_threshold=1.0
        )
        assert n == n_before and strict.usable_beams(scan, people, poses).sum() < 0.8 * n_before
    else:
        assert n == {"keeps all": n_before, "skips all": 0}[outcome]
    # The kernel's angle-sum identity may move a beam end across a cell edge by ~1e-15 m;
    # the sums are otherwise numpy's, bit for bit.
    assert np.mean(got == expect_ll) > 0.99
    assert np.allclose(got, expect_ll, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "option, value",
    [
        ("people_margin", -0.1),
        ("people_margin", float("nan")),
        ("people_margin", "wide"),
        ("beam_skip", "yes"),
        ("beam_skip_distance", 0.0),
        ("beam_skip_distance", float("inf")),
        ("beam_skip_threshold", -0.01),
        ("beam_skip_threshold", 1.5),
        ("beam_skip_threshold", float("nan")),
        ("beam_skip_error_threshold", 1.01),
        ("beam_skip_error_threshold", None),
    ],
)
def test_options_out_of_range_name_the_option(room, option, value):
    with pytest.raises(InputError, match=rf"^{option}: expected") as info:
        model_of(room, **{option: value})
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "people",
    [[1.0, 2.0], [[1.0, 2.0, 3.0]], [[1.0, np.nan]], [[np.inf, 0.0]], "someone"],
)
def test_bad_people_name_people(room, people):
    _, _, obs, truth = room
    model = model_of(room)
    with pytest.raises(InputError, match=r"^people: expected") as info:
        model.log_likelihood(truth.robot_pose[None], obs.lidar, people)
    assert "\n" not in str(info.value)
    with pytest.raises(InputError, match=r"^people: expected"):
        model.usable_beams(obs.lidar, people)


def test_bad_scan_and_poses_name_them(room):
    _, _, obs, _ = room
    model = model_of(room)
    with pytest.raises(InputError, match=r"^ranges: expected the full scan of shape \(360,\)"):
        model.usable_beams(obs.lidar[:10])
    with pytest.raises(InputError, match=r"^poses: expected shape \(N, 3\)"):
        model.usable_beams(obs.lidar, poses=[1.0, 2.0])
    with pytest.raises(InputError, match=r"^poses: expected finite values"):
        model.log_likelihood([[np.nan, 0.0, 0.0]], obs.lidar)


# ---------------------------------------------------------------- filled obstacles

DISC = """
name: disc
bounds: [0, 0, 30, 30]
obstacles:
  - {name: fountain, circle: {center: [15, 15], radius: 5}}
pedestrians:
  - name: far
    count: 1
    route: {loop: [[2, 2], [2.01, 2]], width: 0}
robot:
  starts: [[21, 15, 1.5708]]
"""


def test_an_end_point_inside_a_filled_obstacle_is_not_a_hit():
    """Distances are to the surface: 0.3 m inside the disc scores as 0.3 m outside."""
    scene = parse_scene(DISC, "disc.yaml")
    grid, occupied = occupancy_grid(scene)
    assert occupied[grid.cell_of(np.array([[15.0, 15.0]]))[:2]].all()  # the disc is filled
    model = LikelihoodFieldModel(grid, occupied, np.array([0.0]))
    rows, cols, _ = grid.cell_of(np.array([[15.0, 15.0], [19.7, 15.0], [20.3, 15.0]]))
    centre, inside, outside = model.distance[rows, cols]
    assert centre == model.max_distance  # 5 m from the surface, capped
    assert inside == pytest.approx(outside, abs=grid.resolution)
    assert inside > 0.2


def test_poses_closer_to_a_round_obstacle_do_not_score_better():
    """A robot 1 m from a filled disc with nothing else in range: poses moved towards
    the disc must score worse than the true pose (against the filled disc they had
    scored as well, which pulled the filter inwards and, round the disc, along it)."""
    scene = parse_scene(DISC, "disc.yaml")
    grid, occupied = occupancy_grid(scene)
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    model = LikelihoodFieldModel(grid, occupied, angles, max_beams=360, beam_skip=False)
    truth = np.array([21.0, 15.0, np.pi / 2])
    scan = ray_cast(grid, occupied, truth, angles)
    inward = truth + np.array([[-d, 0.0, 0.0] for d in (0.1, 0.2, 0.3)])
    outward = truth + np.array([[d, 0.0, 0.0] for d in (0.1, 0.2, 0.3)])
    ll_true = model.log_likelihood(truth[None], scan)[0]
    assert np.all(model.log_likelihood(inward, scan) < ll_true)
    assert np.all(model.log_likelihood(outward, scan) < ll_true)


@pytest.mark.parametrize(("n", "max_beams"), [(360, 60), (100, 60), (119, 60), (30, 60)])
def test_the_used_beams_span_the_whole_scan(room, n: int, max_beams: int) -> None:
    scene, _, _, _ = room
    grid, occupied = occupancy_grid(scene)
    angles = -np.pi + 2 * np.pi * np.arange(n) / n
    model = LikelihoodFieldModel(grid, occupied, angles, max_beams=max_beams)
    used = min(n, max_beams)
    assert model.beams.size == used and np.all(np.diff(model.beams) > 0)
    # evenly over the scan: no gap between used beams more than one beam wider than another
    gaps = np.diff(np.r_[model.beams, model.beams[0] + n])
    assert gaps.max() - gaps.min() <= 1
    if n % used == 0:  # every (n / used)-th beam, from the first
        assert np.array_equal(model.beams, np.arange(0, n, n // used))
