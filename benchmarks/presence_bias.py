"""Does a robot's flow map record how many people walk each cell, or where the robot drove?

Run from the repository root::

    python benchmarks/presence_bias.py [--scenes fountain canteen conference] [--mapping-seed 1100]

For each scene it runs the navigation experiment's mapping run (mapping seed
``--mapping-seed``, not the reported 1000-1002; about 2 to 4 minutes per scene) and
compares, cell by cell, the rate the robot's map records (movements its tracker completed
in the cell per second the cell was within the tracker's range, `FlowMap.cell_count` over
`FlowMap.coverage`) with the rate of every pedestrian's movements there (the bird's-eye
map of the same run, over the run's length). If the robot detected a fixed share of the
movements wherever it looked, the ratio of the two would be the same in every cell, and
the flow model's presence ratio (`FlowMatchingModel(presence=True)`) would compare cells
fairly. The script prints the median ratio by the cell's distance from the mapping route
(the robot sees a cell it passes through from close by, one off its route only from
further away or through the crowd) and by the crowd's density there (bird's-eye
movements per second, in thirds of the watched cells), over cells watched at least 30 s
with at least 20 bird's-eye movements.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from crowdmap.experiments.mapping import run_mapping
from crowdmap.experiments.navigation import NavigationConfig, navigation_mapping_config
from crowdmap.sim.scene import load_scene
from numpy.typing import NDArray

DISTANCE_BINS = (0.0, 1.0, 2.0, 3.0, 5.0)  # m from the mapping route
MIN_WATCHED = 30.0  # s
MIN_MOVEMENTS = 20  # bird's-eye movements in a cell


def distance_to_route(
    points: NDArray[np.float64], route: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance (m) of each point (N, 2) to the closed polyline `route` (V, 2)."""
    out = np.full(len(points), np.inf)
    for a, b in zip(route, np.roll(route, -1, axis=0), strict=True):
        ab = b - a
        u = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        out = np.minimum(out, np.hypot(*(points - (a + u[:, None] * ab)).T))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", nargs="+", default=["fountain", "canteen", "conference"])
    p.add_argument("--mapping-seed", type=int, default=1100)
    args = p.parse_args()
    cfg = NavigationConfig()
    print("| scene | cells by | bin | cells | robot rate / bird's-eye rate (median) |")
    print("|---|---|---|---|---|")
    for name in args.scenes:
        scene = load_scene(name)
        mapping = navigation_mapping_config(scene, args.mapping_seed, cfg)
        result = run_mapping(scene, args.mapping_seed, mapping)
        robot, truth = result.robot_map, result.truth_map
        assert robot.coverage is not None  # the mapping run records what it watched
        centres = robot.grid.cell_centers().reshape(-1, 2)
        near = distance_to_route(centres, np.asarray(mapping.route)).reshape(robot.grid.shape)
        watched = robot.coverage
        true_rate = truth.cell_count / mapping.mapping_duration
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = robot.cell_count / watched / true_rate
        usable = (watched >= MIN_WATCHED) & (truth.cell_count >= MIN_MOVEMENTS)
        for lo, hi in itertools.pairwise(DISTANCE_BINS):
            sel = usable & (near >= lo) & (near < hi)
            if np.any(sel):
                print(
                    f"| {name} | distance from route | {lo:g}-{hi:g} m | {int(sel.sum())} "
                    f"| {np.median(ratio[sel]):.2f} |"
                )
        edges = np.quantile(true_rate[usable], [0.0, 1 / 3, 2 / 3, 1.0])
        for j, label in enumerate(("sparse third", "middle third", "dense third")):
            # each cell in one third: the upper edge belongs to the next, but for the last
            upper = true_rate <= edges[j + 1] if j == 2 else true_rate < edges[j + 1]
            sel = usable & (true_rate >= edges[j]) & upper
            print(
                f"| {name} | crowd density | {label} ({edges[j]:.2f}-{edges[j + 1]:.2f} /s) "
                f"| {int(sel.sum())} | {np.median(ratio[sel]):.2f} |"
            )


if __name__ == "__main__":
    main()
