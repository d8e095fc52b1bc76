"""Two navigation sweeps compared run by run: which runs one reaches the goal in and the other not.

Run from the repository root::

    python benchmarks/compare_runs.py BEFORE/results.sqlite AFTER/results.sqlite
        [--localizers crowd]

Both files are ``crowdmap reproduce`` results (opened read-only). Runs are paired by
scene, localizer/planner, task and crowd seed, and each pair must have driven on the same
navigation map (mapping seed); a run in one file only is counted and left out. Printed
per scene and localizer/planner: the goals of each sweep, the runs won (failed before,
succeed after) and lost, and the exact McNemar p-value of the change (two-sided binomial
test of won against won + lost): a change whose p is large is within the churn of runs
that change outcome both ways when a setting changes every particle's weights.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from crowdmap.errors import InputError
from crowdmap.experiments.store import StoredEpisode, read_episodes
from scipy.stats import binomtest

Key = tuple[str, str, int, int]  # scene, localizer/planner, task, crowd seed


def runs(path: Path) -> dict[Key, StoredEpisode]:
    """The navigation runs of a results file that finished, by pairing key."""
    out = {}
    for e in read_episodes(path, "navigation"):
        if e.status == "ok":
            out[(e.scene, e.method, int(e.record["task"]), int(e.record["seed"]))] = e
    if not out:
        raise InputError(f"{path}: no finished navigation runs")
    return out


def main() -> None:
    """Pair the runs, print one row per scene and localizer/planner."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument(
        "--localizers",
        default="ground-truth,amcl,crowd",
        help="comma-separated localizers to show (default: all)",
    )
    args = parser.parse_args()
    try:
        before, after = runs(args.before), runs(args.after)
    except InputError as exc:
        parser.exit(2, f"compare_runs: error: {exc}\n")
    shown = set(args.localizers.split(","))
    common = sorted(before.keys() & after.keys())
    other_map = [
        k for k in common if before[k].record.get("map_seed") != after[k].record.get("map_seed")
    ]
    if other_map:
        k = other_map[0]
        parser.exit(
            2,
            f"compare_runs: error: {len(other_map)} paired runs drove on different maps "
            f"(first: {k[0]} {k[1]} task {k[2]} seed {k[3]}); compare sweeps with the same "
            "navigation maps\n",
        )
    print(
        f"{len(common)} paired runs; {len(before.keys() - after.keys())} only in "
        f"{args.before}, {len(after.keys() - before.keys())} only in {args.after}"
    )
    print()
    print("| scene | localizer/planner | runs | goals before | goals after | won / lost | p |")
    print("|---|---|---|---|---|---|---|")
    cells = sorted({k[:2] for k in common})
    for scene, method in cells:
        if method.split("/")[0] not in shown:
            continue
        keys = [k for k in common if k[:2] == (scene, method)]
        was = [bool(before[k].record["success"]) for k in keys]
        now = [bool(after[k].record["success"]) for k in keys]
        won = sum(n and not w for w, n in zip(was, now, strict=True))
        lost = sum(w and not n for w, n in zip(was, now, strict=True))
        p = binomtest(won, won + lost).pvalue if won + lost else 1.0
        print(
            f"| {scene} | {method} | {len(keys)} | {sum(was)} | {sum(now)} | "
            f"{won} / {lost} | {p:.2g} |"
        )


if __name__ == "__main__":
    main()
