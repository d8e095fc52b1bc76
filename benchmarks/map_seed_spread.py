"""How much does one mapping run decide CrowdLocalizer's navigation success?

Run from the repository root::

    python benchmarks/map_seed_spread.py [--mapping-seeds 1100 1200 1300] [--seeds 100 112]
    python benchmarks/map_seed_spread.py --mapping-planners astar-shortest
    python benchmarks/map_seed_spread.py --planners astar-social,crowdplanner \
        --localizability-penalty 0 1 3

Table 2 drives each scene's runs on three navigation maps (mapping seeds 1000, 1001 and
1002, `ReproduceConfig.navigation_maps`), and its Wilson intervals count only the runs, not
the maps they share. Here each scene's navigation map is built from several mapping seeds
(by default 1100, 1200 and 1300, not the reported 1000), and CrowdLocalizer drives the
same navigation runs (crowd seeds 100 to 111 by default, not the reported 0-49; run i
takes task i % tasks, as in the experiment) with each map. Printed per scene and planner:
the goals reached with each map and the spread between the maps.
``--mapping-planners`` chooses the navigation map's loops
(`crowdmap.experiments.navigation.NavigationConfig.mapping_planners`; by default the
experiment's: A* social, then A* shortest). ``--localizability-penalty`` drives the same
runs with each given `crowdmap.planning.costmap.CostParams.localizability_penalty` (the
flow planners' extra cost per metre where the crowd localizer has little to match; A*
shortest ignores it) on the same maps, one column block per value.
The robot navigates on the maps smoothed, as the experiment does by default
(`crowdmap.experiments.navigation.NavigationConfig.borrow_neighbours`);
``--maps-as-mapped`` drives on the maps as mapped.
"""

from __future__ import annotations

import argparse
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

from crowdmap.experiments.navigation import NavigationConfig, mapping_stage, run_navigation
from crowdmap.planning.planners import PLANNERS
from crowdmap.sim.scene import builtin_scenes, load_scene


def goals(
    scene_name: str,
    mapping_seed: int,
    planners: tuple[str, ...],
    seeds: range,
    cfg: NavigationConfig,
    penalties: tuple[float, ...],
) -> dict[tuple[float, str], int]:
    """Goals reached by CrowdLocalizer with each localizability penalty and planner on
    `seeds`, with the navigation map of `mapping_seed`."""
    scene = load_scene(scene_name)
    flow_map = mapping_stage(scene, mapping_seed, cfg)
    tasks = len(scene.robot.tasks)
    out = {}
    for penalty in penalties:
        run_cfg = replace(cfg, cost=replace(cfg.cost, localizability_penalty=penalty))
        for p in planners:
            out[(penalty, p)] = sum(
                run_navigation(scene, flow_map, "crowd", p, s % tasks, s, run_cfg).success
                for s in seeds
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", default="fountain,canteen,conference")
    parser.add_argument("--mapping-seeds", type=int, nargs="+", default=[1100, 1200, 1300])
    parser.add_argument("--seeds", type=int, nargs=2, default=[100, 112], metavar=("FROM", "TO"))
    parser.add_argument("--planners", default="astar-shortest,astar-social,crowdplanner")
    parser.add_argument("--mapping-planners", default=",".join(NavigationConfig().mapping_planners))
    parser.add_argument(
        "--localizability-penalty",
        type=float,
        nargs="+",
        default=[NavigationConfig().cost.localizability_penalty],
    )
    parser.add_argument(
        "--maps-as-mapped",
        dest="borrow_neighbours",
        action="store_false",
        help="navigate on the maps as mapped, not smoothed (NavigationConfig.borrow_neighbours)",
    )
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    planners = tuple(args.planners.split(","))
    mapping = tuple(args.mapping_planners.split(","))
    for p in planners + mapping:
        if p not in PLANNERS:
            parser.error(f"planner {p!r}: expected one of {', '.join(PLANNERS)}")
    scenes = args.scenes.split(",")
    for s in scenes:
        if s not in builtin_scenes():
            parser.error(f"scene {s!r}: expected one of {', '.join(builtin_scenes())}")
    penalties = tuple(args.localizability_penalty)
    if any(not p >= 0 for p in penalties):
        parser.error(f"--localizability-penalty: expected values >= 0, got {list(penalties)}")
    cfg = replace(
        NavigationConfig(), mapping_planners=mapping, borrow_neighbours=args.borrow_neighbours
    )
    seeds = range(*args.seeds)
    jobs = [(s, m) for s in scenes for m in args.mapping_seeds]
    # spawn, not fork: the core's thread pool does not survive a fork
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {job: pool.submit(goals, *job, planners, seeds, cfg, penalties) for job in jobs}
        results = {job: f.result() for job, f in futures.items()}
    print(
        f"CrowdLocalizer, goals of {len(seeds)} runs (crowd seeds {seeds.start}-"
        f"{seeds.stop - 1}) per navigation map; map loops: {', '.join(mapping)}"
        f"{'; smoothed (borrow_neighbours)' if args.borrow_neighbours else '; as mapped'}"
    )
    for penalty in penalties:
        print(f"localizability penalty {penalty:g}")
        header = " ".join(f"{m:>6d}" for m in args.mapping_seeds)
        print(f"{'scene':12s} {'planner':16s} {header}  spread   total")
        total = 0
        for scene in scenes:
            for p in planners:
                row = [results[(scene, m)][(penalty, p)] for m in args.mapping_seeds]
                cells = " ".join(f"{g:6d}" for g in row)
                total += sum(row)
                print(f"{scene:12s} {p:16s} {cells}  {max(row) - min(row):6d}  {sum(row):6d}")
        print(
            f"all: {total} of {len(seeds) * len(args.mapping_seeds) * len(scenes) * len(planners)}"
        )


if __name__ == "__main__":
    main()
