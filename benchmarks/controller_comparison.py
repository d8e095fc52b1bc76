"""The robot's reactive layer compared: every navground behaviour on the same true-pose runs.

Run from the repository root::

    python benchmarks/controller_comparison.py [--runs 12] [--seed 100] [--workers 2]
    python benchmarks/controller_comparison.py --horizons 1.5 2.5 5 --runs 32 \
        --planners astar-shortest astar-social crowdplanner

Each variant drives the same tasks through the same crowds (run i: task i mod the
scene's tasks, crowd seed ``seed + i``) with the true pose and the shortest-path A*
planner, so that only the reactive layer differs. Variants: today's ORCA as it ran before
(holonomic planning on a differential drive, no acceleration or turn limits), then every
navground behaviour with and without the differential drive's limits (nav2's
velocity-smoother limits) and, for ORCA, each limit alone and the effective centre. Prints per scene
and variant the success rate, collisions with people and with geometry, timeouts, stuck
runs, runs whose behaviour drove the robot to a non-finite pose ("controller failed") and
the mean #CA actions, and writes ``result.json``. The crowd seeds default to 100 onwards,
not the 0-49 that Table 2 reports.

``--horizons`` compares the default robot (ORCA with the drive's limits) at each of these
ORCA time horizons instead of the behaviours, and ``--planners`` drives every planner
named (the flow planners on a navigation map of mapping seed ``seed + 1000``); the last
lines then total each variant's goals, collisions with people and stuck runs over every
scene and planner.
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from crowdmap.experiments.navigation import NavigationConfig, mapping_stage, run_navigation
from crowdmap.flowmap import FlowMap
from crowdmap.planning.planners import PLANNERS
from crowdmap.sim.episode import EpisodeConfig
from crowdmap.sim.navground_adapter import ROBOT_BEHAVIORS, EngineConfig, RobotControl
from crowdmap.sim.scene import load_scene

SCENES = ("fountain", "canteen", "conference")
LIMITED = RobotControl()  # the defaults: the drive's limits (and the default behaviour)


def variants() -> dict[str, RobotControl]:
    """Name -> robot control of every compared variant."""
    free = {"max_angular_speed": math.inf, "max_acceleration": math.inf}
    free["max_angular_acceleration"] = math.inf
    out = {}
    for b in ROBOT_BEHAVIORS:
        limited = replace(LIMITED, behavior=b, effective_center=False)
        if b == "orca":
            out["orca (unlimited, holonomic)"] = replace(limited, **free)
            out["orca (turn limit only, holonomic)"] = replace(
                limited, max_acceleration=math.inf, max_angular_acceleration=math.inf
            )
            out["orca (acceleration limits only, holonomic)"] = replace(
                limited, max_angular_speed=math.inf
            )
            out["orca (limits, holonomic)"] = limited
            out["orca (limits, effective centre)"] = replace(limited, effective_center=True)
        else:
            out[f"{b} (unlimited)"] = replace(limited, **free)
            out[f"{b} (limits)"] = limited
    return out


_FLOW_MAPS: dict[str, FlowMap] = {}  # each worker's copy, set by `_init`


def _init(flow_maps: dict[str, FlowMap]) -> None:
    _FLOW_MAPS.update(flow_maps)


def _one(
    job: tuple[str, str, str, int, int, RobotControl],
) -> tuple[str, str, dict[str, object]]:
    scene_name, variant, planner, task, seed, control = job
    cfg = NavigationConfig(episode=EpisodeConfig(engine=EngineConfig(robot=control)))
    run = run_navigation(
        load_scene(scene_name),
        _FLOW_MAPS[scene_name],
        "ground-truth",
        planner,
        task,
        seed,
        cfg,
    )
    return scene_name, variant, run.record()


def main() -> None:
    """Run every variant, print the table, write result.json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="runs per scene and variant")
    parser.add_argument("--seed", type=int, default=100, help="first crowd seed")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    parser.add_argument("--out", type=Path, default=Path("controller_comparison"))
    parser.add_argument(
        "--only", nargs="+", default=None, help="run only the variants whose name contains one"
    )
    parser.add_argument(
        "--horizons", nargs="+", type=float, default=None, help="compare these ORCA horizons, s"
    )
    parser.add_argument(
        "--planners", nargs="+", default=["astar-shortest"], choices=PLANNERS, metavar="PLANNER"
    )
    args = parser.parse_args()
    if args.horizons is not None:
        candidates = {
            f"orca (limits), horizon {h:g} s": replace(LIMITED, horizon=h) for h in args.horizons
        }
    else:
        candidates = variants()
    chosen = {
        k: v
        for k, v in candidates.items()
        if args.only is None or any(part in k for part in args.only)
    }
    # the costmap's flow layer, from a mapping run of a seed other than Table 2's
    flow_maps = {name: mapping_stage(load_scene(name), args.seed + 1000) for name in args.scenes}
    jobs = []
    for name in args.scenes:
        tasks = len(load_scene(name).robot.tasks)
        for variant, control in chosen.items():
            for planner in args.planners:
                key = variant if len(args.planners) == 1 else f"{variant} / {planner}"
                jobs += [
                    (name, key, planner, i % tasks, args.seed + i, control)
                    for i in range(args.runs)
                ]
    results: dict[str, dict[str, list[dict[str, object]]]] = {}
    with ProcessPoolExecutor(args.workers, initializer=_init, initargs=(flow_maps,)) as pool:
        for scene_name, variant, record in pool.map(_one, jobs):
            results.setdefault(scene_name, {}).setdefault(variant, []).append(record)
    width = max(len(k) for by in results.values() for k in by)
    print(
        f"{'scene':11s} {'variant':{width}s} success  people  geometry  timeout  stuck  failed  #CA"
    )
    for scene_name, by_variant in results.items():
        for variant, rows in by_variant.items():
            reasons = [str(r["reason"]) for r in rows]
            print(
                f"{scene_name:11s} {variant:{width}s} "
                f"{np.mean([bool(r['success']) for r in rows]):7.2f}  "
                f"{reasons.count('collision-pedestrian'):6d}  "
                f"{sum(x in ('collision-wall', 'collision-obstacle') for x in reasons):8d}  "
                f"{reasons.count('timeout'):7d}  {reasons.count('stuck'):5d}  "
                f"{reasons.count('controller failed'):6d}  "
                f"{np.mean([float(r['ca_actions']) for r in rows]):5.1f}",
                flush=True,
            )
    if len(args.planners) > 1 or len(args.scenes) > 1:
        print(f"\n{'variant, every scene and planner':{width}s} goals  people  stuck")
        for variant in chosen:
            rows = [
                r
                for by_variant in results.values()
                for key, records in by_variant.items()
                if key == variant or key.startswith(f"{variant} / ")
                for r in records
            ]
            reasons = [str(r["reason"]) for r in rows]
            print(
                f"{variant:{width}s} {sum(bool(r['success']) for r in rows):3d}/{len(rows):<3d} "
                f"{reasons.count('collision-pedestrian'):6d}  {reasons.count('stuck'):5d}"
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "result.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
