"""Parallel scaling of `crowdmap reproduce`'s runner on a fixed small sweep.

Run from the repository root on an otherwise idle machine::

    python benchmarks/reproduce_scaling.py [--skip-ray]

Runs the same sweep (2 scenes, each with a 60 s patrol map, three navigation maps of 60 s
per loop, 4 localization seeds of 30 s and 4 navigation runs with ground-truth localization
for each of the three planners: 40 episodes) three times into fresh folders: local backend
with 1 worker, with 2 workers, and a local Ray instance with 2 CPUs. Prints wall time,
episodes per minute and the parallel efficiency against one worker (speed-up / workers),
and checks that the three results files hold identical records. Target: 2 workers at least
1.8x one worker.
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
import time
from pathlib import Path

from crowdmap.experiments.localization import LocalizationConfig
from crowdmap.experiments.mapping import MappingConfig
from crowdmap.experiments.navigation import NavigationConfig
from crowdmap.experiments.runner import run_sweep
from crowdmap.experiments.sweep import ReproduceConfig

SWEEP = ReproduceConfig(
    scenes=("fountain", "canteen"),
    mapping=MappingConfig(mapping_duration=60.0, testing_windows=0),
    localization=LocalizationConfig(duration=30.0, mapping_duration=60.0),
    localization_seeds=4,
    navigation=NavigationConfig(mapping_duration=60.0, min_timeout=20.0, timeout_per_metre=0.5),
    navigation_runs=4,
    localizers=("ground-truth",),
)


def records(path: Path) -> dict[str, tuple[str, str]]:
    """key -> (status, record JSON) of a results file."""
    with sqlite3.connect(path) as db:
        return {k: (s, r) for k, s, r in db.execute("SELECT key, status, record FROM episodes")}


def main() -> None:
    """Print one line per backend and worker count."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-ray", action="store_true", help="only the local backend")
    args = parser.parse_args()
    n = len(SWEEP.episodes())
    runs = [("local", 1), ("local", 2)] + ([] if args.skip_ray else [("ray", 2)])
    base, results = None, []
    print(f"{n} episodes per sweep")
    for backend, workers in runs:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run_sweep(SWEEP, Path(tmp), backend, workers).close()
            wall = time.perf_counter() - t0
            results.append(records(Path(tmp) / "results.sqlite"))
        base = base or wall
        speedup = base / wall
        print(
            f"  {backend:5s} {workers} worker(s): {wall:6.1f} s, {n / wall * 60:5.1f} episodes/min,"
            f" speed-up {speedup:.2f}x, efficiency {speedup / workers:.2f}"
        )
    same = all(r == results[0] for r in results[1:])
    print(f"identical records across runs: {same}; target: 2 local workers >= 1.8x one worker")


if __name__ == "__main__":
    main()
