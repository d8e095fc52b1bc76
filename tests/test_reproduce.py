"""The reproduce runner: resume after SIGKILL, identical backends, recorded failures, report."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from _cli import crowdmap
from crowdmap.errors import InputError
from crowdmap.experiments.localization import LocalizationConfig
from crowdmap.experiments.mapping import MappingConfig
from crowdmap.experiments.navigation import NavigationConfig
from crowdmap.experiments.report import write_report
from crowdmap.experiments.runner import run_sweep
from crowdmap.experiments.store import ResultStore, read_episodes
from crowdmap.experiments.sweep import (
    Episode,
    ReproduceConfig,
    map_for,
    run_episode,
    task_count,
)
from crowdmap.localization.localizer import FilterConfig

#: A sweep of seconds: one scene, short episodes, and a replay of a missing recording
#: (an episode that fails inside, which must be recorded and not stop the sweep).
TINY = ReproduceConfig(
    scenes=("fountain",),
    mapping=MappingConfig(mapping_duration=20.0, testing_windows=0),
    localization=LocalizationConfig(
        duration=5.0, mapping_duration=20.0, filter=FilterConfig(n_particles=50)
    ),
    localization_seeds=1,
    navigation=NavigationConfig(
        mapping_duration=20.0,
        min_timeout=3.0,
        timeout_per_metre=0.05,
        filter=FilterConfig(n_particles=50),
    ),
    navigation_runs=3,
    navigation_maps=2,
    localizers=("ground-truth",),
    planners=("astar-shortest",),
    data=("no/such/recording/obsmat.txt",),
)


def _records(path: Path) -> dict[str, tuple[str, str | None, str | None]]:
    """key -> (status, record JSON, first error line), without wall times."""
    with sqlite3.connect(path) as db:
        rows = db.execute("SELECT key, status, record, error FROM episodes").fetchall()
    return {k: (s, r, e.splitlines()[0] if e else None) for k, s, r, e in rows}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted local sweep of TINY."""
    out = tmp_path_factory.mktemp("reference")
    run_sweep(TINY, out, "local", workers=2).close()
    return out


def test_a_results_file_is_read_without_being_changed(reference: Path, tmp_path: Path) -> None:
    db = reference / "results.sqlite"
    before = db.read_bytes()
    eps = read_episodes(db, "navigation")
    assert db.read_bytes() == before  # opened read-only
    store = ResultStore(db, TINY.hash, TINY.to_json())
    try:
        assert eps and eps == store.episodes("navigation")
    finally:
        store.close()
    (tmp_path / "notes.sqlite").write_text("not a database")
    with pytest.raises(InputError, match=r"notes\.sqlite: not a crowdmap results file"):
        read_episodes(tmp_path / "notes.sqlite")
    with pytest.raises(InputError, match="no such results file"):
        read_episodes(tmp_path / "missing.sqlite")


def test_sweep_records_every_episode_and_the_failure(reference: Path) -> None:
    records = _records(reference / "results.sqlite")
    assert set(records) == {e.key for e in TINY.episodes()}
    # navigation runs on a map built along the scene's tasks, localization on the patrol's
    # (TINY: 3 runs on 2 maps, so run 2 drives on run 0's map again)
    assert records["mapping/fountain/tasks/1000/0"][0] == "ok"
    assert records["mapping/fountain/tasks/1001/0"][0] == "ok"
    assert "mapping/fountain/tasks/1002/0" not in records
    assert records["mapping/fountain//1000/0"][0] == "ok"
    for run, map_seed in ((0, 1000), (1, 1001), (2, 1000)):
        nav = Episode("navigation", "fountain", "ground-truth/astar-shortest", run, run)
        assert map_for(TINY, nav) == ("fountain", "tasks", map_seed)
        record = json.loads(records[nav.key][1] or "{}")
        assert record["map_seed"] == map_seed
    assert map_for(TINY, Episode("localization", "fountain", "", 0)) == ("fountain", "", 1000)
    failed = {k: v for k, v in records.items() if v[0] == "error"}
    assert list(failed) == ["replay/recording/no/such/recording/obsmat.txt/0/0"]
    assert "no/such/recording" in (failed[next(iter(failed))][2] or "")


@pytest.mark.slow
def test_resume_after_sigkill_gives_the_same_results(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    script = (
        "import sys; from pathlib import Path\n"
        "sys.path.insert(0, sys.argv[2])\n"
        "from test_reproduce import TINY\n"
        "from crowdmap.experiments.runner import run_sweep\n"
        "run_sweep(TINY, Path(sys.argv[1]), 'local', workers=1)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(out), str(Path(__file__).parent)],
        start_new_session=True,
    )
    db = out / "results.sqlite"
    deadline = time.monotonic() + 120
    n = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if db.exists():
            with sqlite3.connect(db) as con:
                try:
                    n = con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
                except sqlite3.OperationalError:
                    n = 0
            if n >= 2:
                break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the main process and its workers, at once
    proc.wait()
    partial = _records(db)
    assert 2 <= len(partial) < len(TINY.episodes())
    run_sweep(TINY, out, "local", workers=2).close()
    assert _records(db) == _records(reference / "results.sqlite")


@pytest.mark.slow
def test_ray_backend_gives_identical_results(reference: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    run_sweep(TINY, tmp_path, "ray", workers=2).close()
    assert _records(tmp_path / "results.sqlite") == _records(reference / "results.sqlite")


def test_report_has_every_table_and_figure(reference: Path, tmp_path: Path) -> None:
    store = ResultStore(reference / "results.sqlite", TINY.hash, TINY.to_json())
    report = write_report(store, TINY, tmp_path).read_text()
    store.close()
    for heading in (
        "## Setup: the paper's and ours",
        "## Mapping quality",
        "## Table 1: localization",
        "## Table 2: navigation",
        "## Where we agree and disagree with the paper",
        "## Failed episodes",
    ):
        assert heading in report
    assert "| fountain | ground-truth/astar-shortest | 3 |" in report
    assert "[3.470]" in report  # the paper's Table 1 value beside ours
    rows = [r.split(" | ") for r in report.splitlines() if r.startswith("| fountain | ")]
    table2 = [r for r in rows if "/" in r[1] and len(r) > 5]  # localizer/planner rows
    assert table2 and "| by estimate |" in report and "| stopped | confirmed |" in report
    # #CA per 100 m driven, then by the second detector: one row per scene and
    # localizer each, a column per planner
    _per_100m, sustained = [r for r in rows if r[1] == "ground-truth" and len(r) == 3]
    assert "#CA actions per 100 m driven" in report and "by a second detector" in report
    assert report.index("per 100 m driven") < report.index("by a second detector")
    assert float(sustained[2].split()[0]) <= float(table2[0][7].split()[0])  # never more
    # successes per navigation map: runs 0 and 2 on map 1000, run 1 on map 1001
    by_map = [r for r in rows if "/" in r[1] and len(r) == 4]
    assert "| map 1000 | map 1001 |" in report
    assert [(r[2].split("/")[1], r[3].split("/")[1]) for r in by_map] == [("2", "1 |")]
    assert "mapping seeds 1000-1001; the k-th run of task t on map (t + k) mod 2)" in report
    # and per task: one run of each of tasks 0, 1 and 2
    assert "| task 0 | task 1 | task 2 |" in report
    by_task = [r for r in rows if "/" in r[1] and len(r) == 5]
    assert [[c.strip(" |").split("/")[1] for c in r[2:]] for r in by_task] == [["1", "1", "1"]]
    for r in table2:  # the arrivals by estimate add the off-goal stops to the successes
        off_goal = int(r[13])
        assert float(r[6]) == pytest.approx(float(r[3]) + off_goal / int(r[2]), abs=0.006)
    for line in report.splitlines():
        if line.startswith("!["):
            assert (tmp_path / line.split("(")[1].rstrip(")")).exists(), line
    assert "quick run" not in report
    store = ResultStore(reference / "results.sqlite", TINY.hash, TINY.to_json())
    quick = write_report(store, TINY, tmp_path / "quick", quick=True).read_text()
    store.close()
    assert "(quick run:" in quick.splitlines()[0]
    verdicts = [line for line in quick.splitlines() if line.startswith("- ") and "*" in line]
    assert verdicts and all(line.startswith("- (quick run) ") for line in verdicts)
    # a sweep this small separates nothing: no verdict is called
    assert not any(": agree" in v or ": disagree" in v for v in verdicts)


def test_verdicts_are_called_only_where_intervals_separate() -> None:
    from crowdmap.experiments.report import _interval_verdict, _mse_verdict

    assert _mse_verdict((0.5, 0.1, 10), (3.0, 0.5, 10)) == "agree"
    assert _mse_verdict((3.0, 0.5, 10), (0.5, 0.1, 10)) == "disagree"
    assert _mse_verdict((0.5, 1.0, 10), (0.9, 1.0, 10)) == "undecided"
    assert _mse_verdict((0.5, 0.0, 1), (3.0, 0.0, 1)) == "undecided"  # one seed: no spread
    assert _interval_verdict((0.8, 0.95), (0.4, 0.7), higher=True) == "agree"
    assert _interval_verdict((0.5, 0.9), (0.4, 0.7), higher=True) == "undecided"
    assert _interval_verdict((10.0, 20.0), (25.0, 30.0), higher=False) == "agree"
    assert _interval_verdict((float("nan"),) * 2, (0.0, 1.0), higher=True) == "undecided"


def test_other_config_is_refused_unless_forced(reference: Path, tmp_path: Path) -> None:
    db = tmp_path / "results.sqlite"
    db.write_bytes((reference / "results.sqlite").read_bytes())
    other = replace(TINY, localization_seeds=2)
    with pytest.raises(InputError, match=r"different configuration \(localization_seeds: 1 -> 2"):
        ResultStore(db, other.hash, other.to_json())
    store = ResultStore(db, other.hash, other.to_json(), force=True)
    assert store.done() == set()
    store.close()


def test_failed_episodes_are_retried_on_resume(reference: Path, tmp_path: Path) -> None:
    (tmp_path / "results.sqlite").write_bytes((reference / "results.sqlite").read_bytes())
    store = ResultStore(tmp_path / "results.sqlite", TINY.hash, TINY.to_json())
    failed = "replay/recording/no/such/recording/obsmat.txt/0/0"
    assert failed not in store.done() and len(store.done()) == len(TINY.episodes()) - 1
    store.close()
    run_sweep(TINY, tmp_path, "local", workers=1).close()  # reruns the failure alone
    assert _records(tmp_path / "results.sqlite") == _records(reference / "results.sqlite")


@pytest.mark.slow
def test_bad_runner_arguments(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(InputError, match="--backend: expected one of local, ray"):
        run_sweep(TINY, tmp_path, "dask")
    with pytest.raises(InputError, match="--workers: expected at least 1"):
        run_sweep(TINY, tmp_path, "local", workers=0)
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(InputError, match=r"pip install 'crowdmap\[ray\]'"):
        run_sweep(replace(TINY, data=()), tmp_path / "r", "ray", workers=1)
    with pytest.raises(InputError, match="scene: expected one of"):
        ReproduceConfig(scenes=("atlantis",))
    with pytest.raises(InputError, match="scenes: expected distinct names"):
        ReproduceConfig(scenes=("fountain", "fountain"))
    with pytest.raises(InputError, match="navigation_maps"):
        ReproduceConfig(navigation_maps=0)

    for args, message in (
        (["--scenes", "atlantis"], "--scenes: expected a comma-separated list"),
        (["--workers", "0"], "--workers: expected at least 1"),
        (["--navigation-maps", "0"], "--navigation-maps: expected at least 1"),
    ):
        res = crowdmap("reproduce", "--quick", "--out", tmp_path / "cli", *args)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr
    res = crowdmap("reproduce", "--backend", "dask", "--out", tmp_path / "cli")
    assert res.returncode == 2 and "dask" in res.stderr


def test_every_task_meets_every_navigation_map() -> None:
    # the canteen has 3 tasks: with run i on map i mod 3, task t would meet map t only
    config = ReproduceConfig(scenes=("canteen",), navigation_runs=18, navigation_maps=3)
    tasks = task_count("canteen")
    assert tasks == 3
    pairs = [(i % tasks, config.navigation_map("canteen", i)) for i in range(18)]
    assert sorted(set(pairs)) == [(t, m) for t in range(3) for m in range(3)]
    assert all(pairs.count(p) == 2 for p in set(pairs))
    assert [config.navigation_map("canteen", i) for i in range(4)] == [0, 1, 2, 1]
    assert config.navigation_map_seed("canteen", 3) == 1001
    # only the maps some run drives on are built
    few = ReproduceConfig(scenes=("canteen",), navigation_runs=1, navigation_maps=3)
    maps = [e for e in few.episodes() if e.kind == "mapping" and e.method == "tasks"]
    assert [e.seed for e in maps] == [1000]


def test_replay_episode_on_a_real_recording(eth_ucy_scene) -> None:
    path = eth_ucy_scene("zara01")
    record, blob = run_episode(TINY, Episode("replay", "zara01", str(path), 0))
    assert blob is None and record["pedestrians"] == 148
    assert 0.4 < record["held_out"]["q"] < 0.8
    # With the default (calibrated) odometry one pedestrian's walk is too short for drift:
    # odometry stays within decimetres and the crowd filter within about its initial
    # spread; that the filter corrects drifting odometry on this recording is
    # test_localization's test_replay_on_zara01_beats_odometry.
    assert record["odometry"]["rmse"] < 0.5
    assert record["crowd"]["rmse"] < 1.0
    json.dumps(record)


def test_a_package_upgrade_is_a_different_configuration(
    reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Results computed with another navground (or numpy, ...) are not resumed into."""
    import crowdmap.experiments.sweep as sweep

    db = tmp_path / "results.sqlite"
    db.write_bytes((reference / "results.sqlite").read_bytes())
    real = sweep.metadata.version
    monkeypatch.setattr(
        sweep.metadata, "version", lambda name: "0.0.1" if name == "navground" else real(name)
    )
    assert TINY.as_dict()["versions"]["navground"] == "0.0.1"
    with pytest.raises(InputError, match=r"different configuration \(versions.navground"):
        ResultStore(db, TINY.hash, TINY.to_json())


def test_progress_estimates_the_time_left_per_kind_of_episode() -> None:
    from collections import Counter

    from crowdmap.experiments.runner import _Progress

    lines: list[str] = []
    bar = _Progress(7, 0, Counter(mapping=2, navigation=5), 2, lines.append)
    bar.update("mapping", ok=True, wall=600.0)
    # one mapping episode of 10 min left, on 2 workers; navigation not timed yet
    assert bar.eta() == (300.0, ["navigation"])
    bar.update("mapping", ok=True, wall=600.0)
    bar.update("navigation", ok=True, wall=6.0)
    bar.update("navigation", ok=False, wall=2.0)
    bar.update("navigation", ok=False)  # never ran (no map): not timed
    assert bar.eta() == (2 * 4.0 / 2, [])
    bar.close()
    assert lines[-1].startswith("[5/7] mapping 2, navigation 3, errors 2;")
    assert lines[-1].endswith("about 0.1 min left")


def test_the_setup_table_says_when_the_navigation_maps_are_smoothed() -> None:
    from crowdmap.experiments.report import _setup

    off = replace(TINY, navigation=replace(TINY.navigation, borrow_neighbours=False))
    assert "smoothed (neighbours lend modes)" in "\n".join(_setup(TINY))  # the default
    assert "smoothed" not in "\n".join(_setup(off))
    assert off.hash != TINY.hash  # a smoothed sweep never resumes an unsmoothed one
