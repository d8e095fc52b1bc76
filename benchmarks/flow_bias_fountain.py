"""Is the flow model unbiased at the true pose in the fountain, and does a better map help?

Run from the repository root::

    python benchmarks/flow_bias_fountain.py [--seeds 100 107] [--mapping-seed 1100]
    python benchmarks/flow_bias_fountain.py --navigate   # 336 navigation runs more
    python benchmarks/flow_bias_fountain.py --plot docs/figures/fountain_flow_bias.png

The robot drives true-pose runs with A* (social) in the fountain (crowd seeds 100 to 106
by default, not the reported 0-49; tasks 0-2, whose paths go round the fountain). At
every step where it is near the ring (6.5 to 11.5 m from the fountain's centre: the ring
itself; 11 to 14.5 m: its outer edge, where the A* (social) paths mostly run), the flow
model scores the movements it was given there for poses moved radially from the true pose
by -1 to 1 m (heading kept; negative is towards the fountain). Summed over the steps, the
log-likelihood of an unbiased model peaks at 0; a peak at a negative offset pulls
CrowdLocalizer's estimate towards the fountain.

The profiles are printed for these maps, all from mapping runs of seed
``--mapping-seed`` with the navigation experiment's settings:

- ``robot``: the map of the shortest loop only (600 s along the tasks' shortest paths,
  close round the fountain; what the robot's tracker sees);
- ``bird's-eye``: every pedestrian's movements in that run (the ground truth map);
- ``unoccluded``: the same route and tracker, but people and walls hide nobody;
- ``shortest 1200 s``: the same route, twice as long;
- ``both loops 600/1200/2400 s``: the robot first drives the tasks' A* (social) paths,
  planned on the ``robot`` map (about 376 m), then the shortest paths (about 288 m),
  round and round at 0.6 m/s; in 600 s it drives almost only the A* (social) paths.
  The 1200 s one is the navigation experiment's map (its default ``mapping_planners``).

``--navigate`` then runs CrowdLocalizer + A* (social) with each map on crowd seeds 100 to
163 (tasks 0-2, 48 runs) and prints the goals reached and the mean angle about the
fountain by which the estimate was ahead of the truth (in the direction of travel) at
its largest error.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from amcl_fountain import ahead_angle
from crowdmap._files import save_figure
from crowdmap.experiments.mapping import MappingConfig, MappingResult, run_mapping
from crowdmap.experiments.navigation import (
    NavigationConfig,
    NavigationStep,
    navigation_mapping_config,
    navigation_route,
    run_navigation,
)
from crowdmap.flowmap import FlowMap
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.sim.scene import Scene, load_scene
from matplotlib.figure import Figure

CENTRE = np.array([25.0, 25.0])  # the fountain's centre in the built-in scene
BANDS = ((6.5, 11.5), (11.0, 14.5))  # the ring (radius 9 m, 4 m wide) and its outer edge, m
BOTH = ("astar-social", "astar-shortest")  # the A* (social) loop, then the shortest
OFFSETS = np.linspace(-1.0, 1.0, 11)  # radial offsets of the scored poses, m


def maps(scene: Scene, seed: int, cfg: NavigationConfig) -> dict[str, FlowMap]:
    """The maps of the module docstring."""
    shortest = replace(cfg, mapping_planners=("astar-shortest",))
    base = navigation_mapping_config(scene, seed, shortest)
    first: MappingResult = run_mapping(scene, seed, base)
    sensors = replace(base.episode.sensors, occlude_people=False, occlude_static=False)
    unoccluded = replace(base, episode=replace(base.episode, sensors=sensors))
    # the navigation experiment's loops (its first mapping run is `first` again)
    loops = navigation_route(scene, seed, replace(cfg, mapping_planners=BOTH))
    out = {
        "robot": first.robot_map,
        "bird's-eye": first.truth_map,
        "unoccluded": run_mapping(scene, seed, unoccluded).robot_map,
        "shortest 1200 s": run_mapping(
            scene, seed, replace(base, mapping_duration=1200.0)
        ).robot_map,
    }
    for duration in (600.0, 1200.0, 2400.0):
        config: MappingConfig = replace(base, route=loops, mapping_duration=duration)
        out[f"both loops {duration:.0f} s"] = run_mapping(scene, seed, config).robot_map
    return out


def near_steps(
    scene: Scene, flow_map: FlowMap, seed: int, cfg: NavigationConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(true pose, movements) of every step of a true-pose A* (social) run within 15 m
    of the fountain's centre."""
    steps: list[tuple[np.ndarray, np.ndarray]] = []

    def keep(step: NavigationStep) -> None:
        truth, movements = step.truth, step.movements
        if np.hypot(*(truth[:2] - CENTRE)) <= 15.0 and len(movements):
            steps.append((truth, movements))

    task = seed % len(scene.robot.tasks)
    run_navigation(scene, flow_map, "ground-truth", "astar-social", task, seed, cfg, on_step=keep)
    return steps


def profile(
    flow_map: FlowMap, steps: list[tuple[np.ndarray, np.ndarray]], band: tuple[float, float]
) -> np.ndarray:
    """Summed log-likelihood of the movements of the steps whose true pose is in `band`
    (m from the centre) at each radial offset, minus that at the true pose, shape
    (len(OFFSETS),)."""
    model = FlowMatchingModel(flow_map)
    total = np.zeros(len(OFFSETS))
    for truth, movements in steps:
        radius = float(np.hypot(*(truth[:2] - CENTRE)))
        if not band[0] <= radius <= band[1]:
            continue
        out = (truth[:2] - CENTRE) / radius
        poses = np.array([[*(truth[:2] + d * out), truth[2]] for d in OFFSETS])
        ll = model.log_likelihood(poses, movements)
        total += ll - ll[np.argmin(np.abs(OFFSETS))]
    return total


def navigate(scene: Scene, flow_map: FlowMap, cfg: NavigationConfig) -> tuple[int, int, float]:
    """CrowdLocalizer + A* (social) on crowd seeds 100-163, tasks 0-2: (goals, runs, mean
    lead about the fountain at the largest error, rad)."""
    goals, leads = 0, []
    for seed in range(100, 164):
        task = seed % len(scene.robot.tasks)
        if task == 3:
            continue
        run = run_navigation(scene, flow_map, "crowd", "astar-social", task, seed, cfg)
        err = np.hypot(*(run.truth[:, :2] - run.estimate[:, :2]).T)
        goals += run.success
        leads.append(ahead_angle(run.truth, run.estimate, int(np.argmax(err))))
    return goals, len(leads), float(np.mean(leads))


def plot(profiles: dict[tuple[float, float], dict[str, np.ndarray]], path: Path) -> None:
    """One panel per band: each map's summed log-likelihood against the radial offset."""
    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, len(profiles))
    for ax, (band, by_map) in zip(axes, profiles.items(), strict=True):
        for name, total in by_map.items():
            style = "-" if name in ("robot", "bird's-eye") else "--"
            ax.plot(OFFSETS, total, style, marker="o", markersize=3, label=name)
        ax.axvline(0.0, color="grey", linewidth=0.8)
        ax.set_title(f"true pose {band[0]:g}-{band[1]:g} m from the fountain's centre")
        ax.set_xlabel("radial offset of the scored pose, m (negative: towards the fountain)")
        ax.set_ylabel("log-likelihood minus that at the true pose")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    """Print each map's profiles and the offset each run's steps prefer, then (with
    ``--navigate``) each map's navigation."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=(100, 107), metavar=("FROM", "TO"))
    parser.add_argument("--mapping-seed", type=int, default=1100)
    parser.add_argument("--navigate", action="store_true", help="also run the navigation")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw the profiles there")
    args = parser.parse_args()
    cfg = NavigationConfig()
    scene = load_scene("fountain")
    built = maps(scene, args.mapping_seed, cfg)
    runs = [
        near_steps(scene, built["robot"], seed, cfg)
        for seed in range(*args.seeds)
        if seed % len(scene.robot.tasks) != 3
    ]
    profiles: dict[tuple[float, float], dict[str, np.ndarray]] = {}
    for band in BANDS:
        profiles[band] = {}
        steps = sum(
            1 for r in runs for t, _ in r if band[0] <= np.hypot(*(t[:2] - CENTRE)) <= band[1]
        )
        print(
            f"true pose {band[0]:g}-{band[1]:g} m from the centre: {steps} steps, {len(runs)} runs"
        )
        print("map                 " + " ".join(f"{d:+6.1f}" for d in OFFSETS) + "  peak  per run")
        for name, flow_map in built.items():
            rows = np.array([profile(flow_map, r, band) for r in runs])
            total = profiles[band][name] = rows.sum(axis=0)
            best = " ".join(f"{OFFSETS[np.argmax(r)]:+.1f}" for r in rows)
            print(
                f"{name:19s} "
                + " ".join(f"{v:6.1f}" for v in total)
                + f"  {OFFSETS[np.argmax(total)]:+.1f}  {best}"
            )
    if args.plot is not None:
        plot(profiles, args.plot)
    if args.navigate:
        print("CrowdLocalizer + A* (social), seeds 100-163, tasks 0-2")
        for name, flow_map in built.items():
            goals, n, lead = navigate(scene, flow_map, cfg)
            print(
                f"{name:19s} goals {goals:2d} of {n}, mean lead at the largest error"
                f" {lead:+.3f} rad",
                flush=True,
            )


if __name__ == "__main__":
    main()
