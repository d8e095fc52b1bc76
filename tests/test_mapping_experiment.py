"""The mapping experiment on a short fountain run, and the simulator's commands."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from crowdmap.errors import InputError
from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.sim.birdseye import BirdsEyeCamera
from crowdmap.sim.episode import CrowdEpisode
from crowdmap.sim.scene import load_scene


@pytest.fixture(scope="module")
def fountain_result():
    config = MappingConfig(mapping_duration=60.0, testing_window=20.0, testing_windows=1)
    return run_mapping(load_scene("fountain"), seed=0, config=config)


def test_mapping_beats_an_uninformed_map_on_what_it_mapped(fountain_result):
    s = fountain_result.summary()
    # Measured (seed 0): q_hat 0.89 / q 0.82 on mapped cells; uninformed q about 0.22.
    assert s["mapping_q_hat_covered"] > 0.75
    assert s["mapping_q_covered"] > s["uninformed_q_covered"] + 0.3
    assert s["testing_q_covered"] > s["uninformed_q_covered"] + 0.25
    assert 0.0 < s["mapping_coverage"] < 0.5  # a 60 s patrol sees part of the plaza
    assert s["mapped_cells"] > 30


def test_quality_is_reported_over_time(fountain_result):
    t = fountain_result.times
    assert t.size >= 5 and np.all(np.diff(t) > 0)
    coverage = fountain_result.curve("coverage")
    assert coverage[-1] > coverage[0]  # the robot keeps discovering cells


def test_birdseye_camera_measures_true_movements():
    episode = CrowdEpisode(load_scene("conference"))
    _, truth0 = episode.reset(seed=0)
    camera = BirdsEyeCamera(dt=1.0)
    camera.add(truth0)
    for _ in range(9):
        _, truth = episode.step([0.0, 0.0])
        assert camera.add(truth).shape == (0, 4)
    _, truth = episode.step([0.0, 0.0])
    obs = camera.add(truth)
    same = np.intersect1d(truth0.ids, truth.ids)
    assert obs.shape == (same.size, 4)
    i = int(np.flatnonzero(truth0.ids == same[0])[0])
    j = int(np.flatnonzero(truth.ids == same[0])[0])
    d = truth.xy[j] - truth0.xy[i]
    np.testing.assert_allclose(obs[0], [*truth0.xy[i], np.hypot(*d), np.arctan2(d[1], d[0])])


def test_birdseye_camera_around_the_robot_keeps_a_distance_band():
    episode = CrowdEpisode(load_scene("fountain"))
    _, truth0 = episode.reset(seed=0)
    everyone, band = BirdsEyeCamera(dt=1.0), BirdsEyeCamera(dt=1.0, around_robot=(1.0, 4.0))
    everyone.add(truth0)
    band.add(truth0)
    for _ in range(10):
        _, truth = episode.step([0.0, 0.0])
        all_obs, kept = everyone.add(truth), band.add(truth)
    r = np.hypot(*(all_obs[:, :2] - truth0.robot_pose[:2]).T)
    inside = (r >= 1.0) & (r <= 4.0)
    assert 0 < inside.sum() < len(all_obs)  # the band keeps some and drops some
    np.testing.assert_array_equal(kept, all_obs[inside])
    for bad in ((3.0, 1.0), (-1.0, 2.0), (float("nan"), 2.0), (1.0, 2.0, 3.0)):
        with pytest.raises(InputError, match="around_robot"):
            BirdsEyeCamera(around_robot=bad)


def crowdmap(*args: str | Path) -> subprocess.CompletedProcess[str]:
    code = "from crowdmap.cli import main; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.mark.slow
def test_scene_commands(tmp_path):
    listing = crowdmap("scenes")
    assert listing.returncode == 0
    for line in ("fountain", "50 x 50", "0.130", "325", "conference", "canteen"):
        assert line in listing.stdout
    shown = crowdmap("show-scene", "canteen", "--out", tmp_path / "c.png")
    assert shown.returncode == 0 and (tmp_path / "c.png").stat().st_size > 10_000
    bad = crowdmap("show-scene", "atrium", "--out", tmp_path / "a.png")
    assert bad.returncode == 2 and "no such scene" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_simulate_and_mapping_commands(tmp_path):
    run = crowdmap(
        "simulate",
        "conference",
        "--duration",
        "3",
        "--out",
        tmp_path / "r.npz",
        "--video",
        tmp_path / "r.gif",
    )
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "r.npz").is_file() and (tmp_path / "r.gif").stat().st_size > 10_000
    result = crowdmap(
        "experiment",
        "mapping",
        "conference",
        "--duration",
        "20",
        "--testing-window",
        "10",
        "--windows",
        "1",
        "--out",
        tmp_path / "m",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    scores = json.loads(result.stdout)
    for key in ("mapping_q_hat", "testing_q_hat", "mapping_q", "testing_q"):
        assert 0.0 <= scores[key] <= 1.0
    for name in ("mapping_quality.png", "testing_loss.png", "robot_map.npz", "result.json"):
        assert (tmp_path / "m" / name).is_file()
