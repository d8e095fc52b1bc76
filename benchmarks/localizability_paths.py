"""Where do the flow planners take a crowd-localized robot, with and without the
localizability penalty?

Run from the repository root::

    python benchmarks/localizability_paths.py [--scene conference] [--mapping-seed 1100]
    python benchmarks/localizability_paths.py --mapping-seed 1000 \\
        --plot docs/figures/localizability_conference.png

Builds the navigation map of one mapping run (the navigation experiment's settings;
mapping seed 1100 by default, a tuning seed, not one of the reported 1000-1002), then
plans every task of the scene with A* (social) on the costmap of a robot that localizes
by the crowd (`crowdmap.experiments.navigation.scene_costmap` with ``"crowd"``), once per
``--penalties`` value of `crowdmap.planning.costmap.CostParams.localizability_penalty`.
Printed per task and penalty: the path's length, the share of it from which fewer than
`localizability_rate` mapped movements per second are expected in the tracker's range,
and the longest such stretch. ``--plot`` draws the localizability layer with the paths.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from crowdmap._files import save_figure
from crowdmap.experiments.navigation import NavigationConfig, mapping_stage, scene_costmap
from crowdmap.planning.planners import make_planner
from crowdmap.plotting import check_figure_path
from crowdmap.sim.render import plot_scene
from crowdmap.sim.scene import builtin_scenes, load_scene

STEP = 0.25  # spacing of the points at which a path's localizability is read, m
COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple")


def stretches(below: np.ndarray) -> float:
    """Length of the longest run of True in `below` (points STEP apart), m."""
    longest = run = 0
    for b in below:
        run = run + 1 if b else 0
        longest = max(longest, run)
    return longest * STEP


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scene", default="conference", choices=builtin_scenes())
    parser.add_argument("--mapping-seed", type=int, default=1100)
    parser.add_argument("--penalties", type=float, nargs="+", default=[0.0, 1.0])
    parser.add_argument("--plot", type=Path)
    args = parser.parse_args()
    if any(not p >= 0 for p in args.penalties):
        parser.error(f"--penalties: expected values >= 0, got {args.penalties}")
    if args.plot is not None:
        check_figure_path(args.plot, "--plot")
    scene = load_scene(args.scene)
    base = NavigationConfig()
    flow_map = mapping_stage(scene, args.mapping_seed, base)
    rate = base.cost.localizability_rate
    fig = plot_scene(
        scene,
        title=f"{scene.name}: mapped movements/s in tracking range (map {args.mapping_seed}) "
        "and the A* (social) paths",
        routes=False,
    )
    ax = fig.axes[0]
    print(f"{args.scene}, mapping seed {args.mapping_seed}; A* (social), crowd localizer")
    print(
        f"{'task':>4s} {'penalty':>7s} {'length':>7s} {'below ' + format(rate, 'g') + '/s':>9s}"
        f" {'longest':>8s}"
    )
    for i, penalty in enumerate(args.penalties):
        cfg = replace(base, cost=replace(base.cost, localizability_penalty=penalty))
        costmap = scene_costmap(scene, flow_map, cfg, "crowd")
        layer = costmap.localizability
        assert layer is not None  # built for the crowd localizer
        if i == 0:
            x0, y0, x1, y1 = costmap.grid.extent
            image = ax.imshow(
                np.clip(layer, 0.0, 4.0 * rate),
                origin="lower",
                extent=(x0, x1, y0, y1),
                cmap="Greys",
                alpha=0.6,
                zorder=0,
            )
            fig.colorbar(image, ax=ax, label="mapped movements per second in range")
        planner = make_planner("astar-social", costmap, snap=True)
        for t, task in enumerate(scene.robot.tasks):
            plan = planner.plan(np.asarray(task.start[:2]), np.asarray(task.goal))
            if not plan.found:
                print(f"{t:4d} {penalty:7g}   no path")
                continue
            xy = plan.xy
            s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))))
            at = np.arange(0.0, s[-1], STEP)
            pts = np.column_stack((np.interp(at, s, xy[:, 0]), np.interp(at, s, xy[:, 1])))
            r, c, inside = costmap.grid.cell_of(pts)
            below = ~inside | (layer[r.clip(0), c.clip(0)] < rate)
            print(f"{t:4d} {penalty:7g} {s[-1]:6.1f}m {below.mean():9.2f} {stretches(below):7.1f}m")
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                color=COLOURS[i % len(COLOURS)],
                lw=1.5,
                label=f"penalty {penalty:g}" if t == 0 else None,
            )
    ax.legend(fontsize=8, loc="upper right")
    if args.plot is not None:
        save_figure(fig, args.plot, dpi=100)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
