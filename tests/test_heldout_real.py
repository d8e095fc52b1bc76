"""Held-out flow matching on the real ETH/UCY recordings (hotel, zara01, zara02).

Each recording is split in time: the first 60 % builds the map, the rest is scored. The map
must beat the uninformed baseline everywhere, and the single most frequent direction per cell
(histogram baseline) on zara01 and zara02. On hotel the histogram baseline currently scores
higher than the map; the test then bounds the gap and reports it (printed and warned).

Run with ``-s`` to see the printed scores.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from crowdmap import CrowdMapper, FlowMap, observations_from_tracks
from crowdmap.baseline_maps import histogram_map, uninformed_map
from crowdmap.datasets import read_tracks
from crowdmap.metrics import HeldOutScore, held_out_score

SCENES = ("hotel", "zara01", "zara02")
TRAIN_SHARE = 0.6
# Measured: map q 0.58-0.65, uninformed q about 0.2.
MARGIN_OVER_UNINFORMED = 0.2
# Measured: zara01 0.579 vs 0.510, zara02 0.600 vs 0.561.
MARGIN_OVER_HISTOGRAM = 0.02
MAP_BEATS_HISTOGRAM = {"zara01", "zara02"}
# hotel, measured: map 0.654 vs histogram 0.718 (its later 40 % is more one-directional per
# cell than its first 60 %; see the README). Guard the known gap against growing.
MAX_GAP_BELOW_HISTOGRAM = 0.10
# Measured: default q 0.58-0.65 vs the paper rule's 0.42-0.45.
MARGIN_OVER_PAPER = 0.05
Q_HAT_TOLERANCE_TO_PAPER = 0.05


def scores(path: Path) -> dict[str, HeldOutScore]:
    tracks = read_tracks(path)
    split = float(tracks.t.min()) + TRAIN_SHARE * tracks.duration
    train = observations_from_tracks(tracks, until=split)
    test = observations_from_tracks(tracks, start=split)

    mapper = CrowdMapper()
    flow_map = mapper.fit(train, source=str(path)).flow_map()
    # Score on what the mapper itself would use: observations at least min_speed fast.
    moving_train = train[train[:, 2] / mapper.dt >= mapper.min_speed]
    paper_map = CrowdMapper(selection="paper").fit(train).flow_map()

    def score(m: FlowMap) -> HeldOutScore:
        return held_out_score(m, test, min_speed=mapper.min_speed, dt=mapper.dt)

    return {
        "map": score(flow_map),
        "uninformed": score(uninformed_map(flow_map)),
        "histogram": score(histogram_map(moving_train, flow_map)),
        "paper": score(paper_map),
    }


@pytest.fixture(scope="module", params=SCENES)
def scene_scores(request, eth_ucy_scene: Callable[[str], Path]):
    scene = request.param
    result = scores(eth_ucy_scene(scene))
    for name, s in result.items():
        print(
            f"\n{scene:7s} {name:10s} q={s.q:.3f} q_hat={s.q_hat:.3f} "
            f"coverage={s.coverage:.3f} mean_directions={s.mean_directions:.2f} "
            f"n={s.n_observations}",
            end="",
        )
    print()
    return scene, result


def test_scores_are_well_formed(scene_scores):
    _, result = scene_scores
    n = {s.n_observations for s in result.values()}
    assert len(n) == 1 and n.pop() > 500
    for s in result.values():
        for value in (s.q, s.q_hat, s.coverage):
            assert math.isfinite(value) and 0.0 <= value <= 1.0
        assert s.q <= s.q_hat + 1e-12
    # The baselines reuse the map's cells, so all cover the same observations.
    assert result["uninformed"].coverage == result["map"].coverage
    assert result["histogram"].coverage <= result["map"].coverage
    assert result["map"].coverage > 0.85
    assert result["uninformed"].mean_directions == 8.0
    assert result["histogram"].mean_directions == 1.0


def test_map_beats_uninformed(scene_scores):
    scene, result = scene_scores
    assert result["map"].q > result["uninformed"].q + MARGIN_OVER_UNINFORMED, scene


def test_map_against_histogram(scene_scores):
    scene, result = scene_scores
    q_map, q_hist = result["map"].q, result["histogram"].q
    assert math.isfinite(q_map) and math.isfinite(q_hist)
    if scene in MAP_BEATS_HISTOGRAM:
        assert q_map > q_hist + MARGIN_OVER_HISTOGRAM, (scene, q_map, q_hist)
        return
    assert q_map > q_hist - MAX_GAP_BELOW_HISTOGRAM, (scene, q_map, q_hist)
    if q_hist >= q_map:
        print(f"{scene}: histogram baseline beats the map: q {q_hist:.3f} vs {q_map:.3f}")
        warnings.warn(
            f"{scene}: the histogram baseline scores q={q_hist:.3f}, above the "
            f"CrowdMapper map's q={q_map:.3f}",
            UserWarning,
            stacklevel=1,
        )


def test_default_selection_beats_paper_rule(scene_scores):
    scene, result = scene_scores
    default, paper = result["map"], result["paper"]
    assert default.q > paper.q + MARGIN_OVER_PAPER, scene
    assert abs(default.q_hat - paper.q_hat) <= Q_HAT_TOLERANCE_TO_PAPER, scene
    # The paper's absolute WSS keeps splitting busy cells.
    assert paper.mean_directions > default.mean_directions, scene


def test_split_is_a_partition_in_time(eth_ucy_scene: Callable[[str], Path]):
    tracks = read_tracks(eth_ucy_scene("zara01"))
    split = float(tracks.t.min()) + TRAIN_SHARE * tracks.duration
    everything = observations_from_tracks(tracks)
    train = observations_from_tracks(tracks, until=split)
    test = observations_from_tracks(tracks, start=split)
    assert train.shape[0] + test.shape[0] == everything.shape[0]
    assert train.shape[0] > test.shape[0] > 0
    np.testing.assert_array_equal(
        np.sort(np.concatenate((train, test)), axis=0), np.sort(everything, axis=0)
    )
