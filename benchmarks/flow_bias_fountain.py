"""Is the flow model unbiased at the true pose in the fountain's ring?

Run from the repository root::

    python benchmarks/flow_bias_fountain.py [--seeds 100 107] [--mapping-seed 1100]

The robot drives true-pose runs with A* (social) in the fountain (crowd seeds 100 to 106
by default, not the reported 0-49; tasks 0-2, whose paths go round the fountain). At
every step where it is in the ring (6.5 to 11.5 m from the fountain's centre), the flow
model scores the movements it was given there for poses moved radially from the true pose
by -1 to 1 m (heading kept; negative is towards the fountain). Summed over the steps, the
log-likelihood of an unbiased model peaks at 0; a peak at a negative offset pulls
CrowdLocalizer's estimate towards the fountain.

The profile is printed for four maps built in the same mapping run (seed
``--mapping-seed``, the navigation experiment's settings):

- ``robot``: the navigation experiment's map (the robot drives the tasks' shortest paths,
  close round the fountain, and maps what its tracker sees);
- ``bird's-eye``: every pedestrian's movements in that run (the ground truth map);
- ``unoccluded``: the same route and tracker, but people and walls hide nobody;
- ``ring route``: the robot first drives the tasks' A* (social) paths, planned on the
  ``robot`` map, then the shortest paths; in the mapping run's duration (600 s at
  0.6 m/s) it drives almost only the A* (social) paths, which take about 376 m.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from crowdmap.experiments.mapping import MappingConfig, MappingResult, run_mapping
from crowdmap.experiments.navigation import (
    NavigationConfig,
    NavigationStep,
    navigation_mapping_config,
    run_navigation,
    task_route,
)
from crowdmap.flowmap import FlowMap
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.sim.scene import Scene, load_scene

CENTRE = np.array([25.0, 25.0])  # the fountain's centre in the built-in scene
RING = (6.5, 11.5)  # the circulating crowd's ring (radius 9 m, 4 m wide), m
OFFSETS = np.linspace(-1.0, 1.0, 11)  # radial offsets of the scored poses, m


def maps(scene: Scene, seed: int, cfg: NavigationConfig) -> dict[str, FlowMap]:
    """The four maps of the module docstring."""
    base = navigation_mapping_config(scene, cfg)
    first: MappingResult = run_mapping(scene, seed, base)
    sensors = replace(base.episode.sensors, occlude_people=False, occlude_static=False)
    unoccluded = replace(base, episode=replace(base.episode, sensors=sensors))
    ring: MappingConfig = replace(
        base,
        route=task_route(scene, cfg, planner="astar-social", flow_map=first.robot_map)
        + task_route(scene, cfg),
    )
    return {
        "robot": first.robot_map,
        "bird's-eye": first.truth_map,
        "unoccluded": run_mapping(scene, seed, unoccluded).robot_map,
        "ring route": run_mapping(scene, seed, ring).robot_map,
    }


def ring_steps(
    scene: Scene, flow_map: FlowMap, seed: int, cfg: NavigationConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(true pose, movements) of every step of a true-pose A* (social) run in the ring."""
    steps: list[tuple[np.ndarray, np.ndarray]] = []

    def keep(step: NavigationStep) -> None:
        truth, movements = step.truth, step.movements
        radius = float(np.hypot(*(truth[:2] - CENTRE)))
        if RING[0] <= radius <= RING[1] and len(movements):
            steps.append((truth, movements))

    task = seed % len(scene.robot.tasks)
    run_navigation(scene, flow_map, "ground-truth", "astar-social", task, seed, cfg, on_step=keep)
    return steps


def profile(flow_map: FlowMap, steps: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Summed log-likelihood of the steps' movements at each radial offset, minus that at
    the true pose, shape (len(OFFSETS),)."""
    model = FlowMatchingModel(flow_map)
    total = np.zeros(len(OFFSETS))
    for truth, movements in steps:
        out = (truth[:2] - CENTRE) / np.hypot(*(truth[:2] - CENTRE))
        poses = np.array([[*(truth[:2] + d * out), truth[2]] for d in OFFSETS])
        ll = model.log_likelihood(poses, movements)
        total += ll - ll[np.argmin(np.abs(OFFSETS))]
    return total


def main() -> None:
    """Print each map's profile and the offset each run's steps prefer."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=(100, 107), metavar=("FROM", "TO"))
    parser.add_argument("--mapping-seed", type=int, default=1100)
    args = parser.parse_args()
    cfg = NavigationConfig()
    scene = load_scene("fountain")
    built = maps(scene, args.mapping_seed, cfg)
    runs = [
        ring_steps(scene, built["robot"], seed, cfg)
        for seed in range(*args.seeds)
        if seed % len(scene.robot.tasks) != 3
    ]
    print(f"{sum(map(len, runs))} steps in the ring from {len(runs)} runs")
    print("map          " + " ".join(f"{d:+6.1f}" for d in OFFSETS) + "  peak  per run")
    for name, flow_map in built.items():
        rows = np.array([profile(flow_map, steps) for steps in runs])
        total = rows.sum(axis=0)
        best = " ".join(f"{OFFSETS[np.argmax(r)]:+.1f}" for r in rows)
        print(
            f"{name:12s} "
            + " ".join(f"{v:6.1f}" for v in total)
            + f"  {OFFSETS[np.argmax(total)]:+.1f}  {best}"
        )


if __name__ == "__main__":
    main()
