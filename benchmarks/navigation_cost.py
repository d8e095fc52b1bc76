"""Where a navigation episode's time goes: the navground physics against everything else.

Run from the repository root on an otherwise idle machine::

    python benchmarks/navigation_cost.py [--runs 1]

For every scene, localizer and planner of the navigation experiment, runs `--runs`
episodes (task i, crowd seed i) with the default `NavigationConfig`, on the navigation map
of mapping seed 1000 (`mapping_stage`: the loops and durations of
`NavigationConfig.mapping_planners` and ``mapping_duration``, as `crowdmap reproduce`).
Prints per scene and localizer
the simulated seconds, the wall time, the share of it spent in navground's world update
(`Engine.physics_seconds`) and the simulation speed; then the overall share. That share of
a sweep's CPU time is a floor no change outside navground can go below.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

from crowdmap.experiments import navigation
from crowdmap.experiments.navigation import (
    NAV_LOCALIZERS,
    NavigationConfig,
    mapping_stage,
    run_navigation,
)
from crowdmap.planning.planners import PLANNERS
from crowdmap.sim.episode import CrowdEpisode
from crowdmap.sim.scene import load_scene

ENGINES: list = []


class _Recorded(CrowdEpisode):
    """A CrowdEpisode that keeps its engines, to read their physics time afterwards."""

    def reset(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        out = super().reset(*args, **kwargs)
        ENGINES.append(self.engine)
        return out


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1, help="episodes per combination")
    args = parser.parse_args()
    navigation.CrowdEpisode = _Recorded  # type: ignore[misc]
    cfg = NavigationConfig()
    head = ("scene", "localizer", "sim s", "wall s", "physics", "x real")
    print(f"{head[0]:11s} {head[1]:13s} " + " ".join(f"{h:>7s}" for h in head[2:]))
    total = [0.0, 0.0]
    for name in ("fountain", "canteen", "conference"):
        scene = load_scene(name)
        flow_map = mapping_stage(scene, 1000, cfg)
        rows: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
        for loc in NAV_LOCALIZERS:
            for planner in PLANNERS:
                for i in range(args.runs):
                    ENGINES.clear()
                    start = time.perf_counter()
                    run = run_navigation(
                        scene, flow_map, loc, planner, i % len(scene.robot.tasks), i, cfg
                    )
                    wall = time.perf_counter() - start
                    row = rows[loc]
                    row[0] += run.time
                    row[1] += wall
                    row[2] += sum(e.physics_seconds for e in ENGINES)
        for loc, (sim, wall, physics) in rows.items():
            print(
                f"{name:11s} {loc:13s} {sim:7.0f} {wall:7.1f} {physics / wall:7.0%} "
                f"{sim / wall:7.1f}"
            )
            total[0] += wall
            total[1] += physics
    print(f"navground's world update: {total[1] / total[0]:.0%} of the episodes' wall time")


if __name__ == "__main__":
    main()
