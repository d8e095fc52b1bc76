"""Rerun recordings: a run logged to .rrd reads back with rerun's own reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")

from _cli import crowdmap
from crowdmap import CrowdMapper, FlowMap
from crowdmap.mapper import borrow_from_neighbours
from crowdmap.rerun_log import RerunLog, summary
from crowdmap.sim.scene import load_scene


def _arrows(path: Path, entity: str) -> int:
    """Arrows logged at `entity` in the recording `path`, read back with rerun's reader."""
    from rerun.chunk import RrdReader

    chunks = [c for c in RrdReader(path).stream() if str(c.entity_path) == entity]
    return sum(
        len(row) for c in chunks for row in c.to_record_batch()["Arrows2D:origins"].to_pylist()
    )


def test_every_layer_is_on_the_timeline(tmp_path: Path):
    scene = load_scene("fountain")
    rng = np.random.default_rng(0)
    fm = (
        CrowdMapper(extent=scene.bounds)
        .fit(np.column_stack((rng.uniform(0, 50, (300, 2)), np.ones(300), np.zeros(300))))
        .flow_map()
    )
    with RerunLog(tmp_path / "r.rrd", scene) as log:
        log.flow_map(fm)
        for k in range(4):
            pose = np.array([10.0 + k, 10.0, 0.3])
            log.step(
                0.1 * k,
                rng.uniform(0, 50, (5, 2)),
                pose,
                estimate=pose + 0.1,
                particles=pose + rng.normal(0, 0.2, (50, 3)),
                path=np.array([[10.0, 10.0], [20.0, 20.0]]),
            )
        log.step(0.4, np.zeros((0, 2)), pose)  # nobody around
        log.step(0.5, [], pose)
    rows = summary(tmp_path / "r.rrd")
    assert rows["/world/people"] == 6 and rows["/world/robot/true"] == 6
    for entity in ("/world/robot/estimate",
                   "/world/robot/particles", "/world/robot/path"):  # fmt: skip
        assert rows[entity] == 4, entity  # the last two steps logged none of these
    assert rows["/world/walls"] == 1 and rows["/world/obstacles"] == 1 and rows["/world/flow"] == 1
    assert _arrows(tmp_path / "r.rrd", "/world/flow") == np.count_nonzero(fm.n_modes)


def test_a_recording_needs_an_rrd_name_and_summary_names_a_missing_file(tmp_path: Path):
    from crowdmap import InputError

    with pytest.raises(InputError, match=r"expected a \.rrd file name"):
        RerunLog(tmp_path / "r.txt", load_scene("canteen"))
    with pytest.raises(InputError, match=r"none\.rrd: no such file"):
        summary(tmp_path / "none.rrd")


def test_simulate_writes_a_recording(tmp_path: Path):
    res = crowdmap("simulate", "canteen", "--duration", "2", "--out", tmp_path / "run.npz",
                   "--rerun", tmp_path / "run.rrd")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert summary(tmp_path / "run.rrd")["/world/people"] == 21  # 0 s and 20 steps
    bad = crowdmap(
        "simulate", "canteen", "--out", tmp_path / "r2.npz", "--rerun", tmp_path / "x.txt"
    )
    assert bad.returncode == 2 and "--rerun" in bad.stderr and not (tmp_path / "r2.npz").exists()


@pytest.mark.slow
def test_experiment_navigation_records_the_first_run_of_each_combination(tmp_path: Path):
    res = crowdmap("experiment", "navigation", "canteen", "--runs", "1", "--mapping-duration",
                   "10", "--localizers", "ground-truth", "--planners", "astar-shortest",
                   "--out", tmp_path / "nav", "--rerun", tmp_path / "nav.rrd")  # fmt: skip
    assert res.returncode == 0, res.stderr
    record = json.loads((tmp_path / "nav" / "result.json").read_text())["records"][0]
    rows = summary(tmp_path / "nav.rrd")
    steps = round(record["time"] / 0.1)
    assert rows["/world/runs/ground-truth/astar-shortest/robot/true"] == steps
    assert rows["/world/runs/ground-truth/astar-shortest/robot/path"] == steps
    assert rows["/world/flow"] == 1
    # the arrows are the map the robot drove on (smoothed by default), not the stored one
    stored = FlowMap.load(tmp_path / "nav" / "flowmap.npz")
    driven = borrow_from_neighbours(stored)
    assert np.count_nonzero(driven.n_modes) > np.count_nonzero(stored.n_modes)
    assert _arrows(tmp_path / "nav.rrd", "/world/flow") == np.count_nonzero(driven.n_modes)


@pytest.mark.slow
def test_experiment_localization_records_every_method(tmp_path: Path):
    res = crowdmap("experiment", "localization", "canteen", "--seeds", "1", "--duration", "3",
                   "--mapping-duration", "10", "--out", tmp_path / "loc",
                   "--rerun", tmp_path / "loc.rrd")  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = summary(tmp_path / "loc.rrd")
    assert rows["/world/runs/seed0/robot/true"] == 30
    for method in ("odometry", "amcl", "crowd", "fused"):
        assert rows[f"/world/runs/seed0/robot/{method}"] == 30, method
    for method in ("amcl", "crowd", "fused"):  # the particle filters
        assert rows[f"/world/runs/seed0/robot/{method}/particles"] == 30, method


def test_a_failed_run_leaves_no_recording(tmp_path: Path):
    with (
        pytest.raises(RuntimeError, match="run failed"),
        RerunLog(tmp_path / "r.rrd", load_scene("canteen")) as log,
    ):
        log.step(0.0, np.zeros((1, 2)), np.zeros(3))
        raise RuntimeError("run failed")
    assert list(tmp_path.iterdir()) == []
