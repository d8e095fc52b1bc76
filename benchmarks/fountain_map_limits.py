"""What limits CrowdLocalizer in the fountain: the robot's own map, or the filter?

Run from the repository root::

    python benchmarks/fountain_map_limits.py [--seeds 100 124] [--mapping-seed 1100]
        [--workers 2] [--variants robot birdseye ...] [--plot PNG]

Every variant drives CrowdLocalizer with the three planners on the same crowd seeds (100
to 123 by default, not the reported 0-49; task = seed mod 4, as in Table 2's turn-taking)
and counts the goals reached (the true pose within 0.5 m of the goal, no collision) and
the median localization RMSE; then, run by run, how many runs each variant won and lost
against the first one listed, with the exact McNemar p-value. All maps come from one
mapping run of ``--mapping-seed`` with the navigation experiment's settings (both loops,
1,200 s):

- ``robot``: the navigation map, the robot's own, as mapped (Table 2 drives on it smoothed);
- ``robot, twice as long``: the same loops mapped for 2,400 s (and ``..., smoothed``);
  ``robot, four times as long, smoothed``: mapped for 4,800 s, smoothed;
- ``birdseye``: every pedestrian's movements in the same mapping run (as a fixed
  overhead camera would record them, no tracker);
- ``birdseye on robot's cells``: the bird's-eye map kept only in the cells the robot's
  map watched (its coverage), so the robot's map and this one differ in their modes
  only, not in where they know anything;
- ``birdseye in the ring``: the robot's map, with the cells of the ring (6.5 to 14.5 m
  from the centre) from the previous map; ``birdseye off the ring``: the other way
  round (the robot's map in the ring, the previous map elsewhere);
- ``robot, smoothed``: the robot's map, every cell without modes given those of its
  busiest neighbour (`NavigationConfig.borrow_neighbours`, the default: what Table 2
  drives on);
- ``birdseye on robot's cells, smoothed``: that map, smoothed the same way;
- ``within range, smoothed``: every pedestrian's movements that start within the
  tracker's range (5 m) of the robot, in the same mapping episode: an ideal tracker, with
  no occlusion, misses or noise, smoothed (``within range, four times as long,
  smoothed``: the same over the 4,800 s mapping run); ``beyond range on robot's cells, smoothed``:
  the movements that start farther than that from the robot, kept in the cells the
  robot's map watched, smoothed (what happened where the robot looked while it was
  elsewhere); ``within range, beyond 2 m, smoothed``: the ideal tracker's movements that
  start 2 to 5 m from the robot (without the people nearest it, who react to it most);
- ``tracker without noise, smoothed``, ``tracker without occlusion by people, smoothed``,
  ``tracker without occlusion by walls, smoothed``, ``tracker without misses, smoothed``:
  the robot's map of the same route and crowd (the route the default tracker's first
  mapping run gave), recorded by its tracker with one effect turned off (position noise
  0, nobody hidden by nearer people, nobody hidden by walls and obstacles, detection
  probability 1), smoothed; ``tracker without noise, four times as long, smoothed`` and
  ``tracker without occlusion by people, four times as long, smoothed``: the same over the
  4,800 s mapping run;
- ``alpha 0.001``, ``alpha 0.0005``: the robot's map with less motion noise in the
  filter (the default is 0.002).

First it compares each robot map with the bird's-eye one cell by cell: in the ring
(6.5 to 14.5 m from the fountain's centre), how many watched cells have one mode in both,
how far apart the two directions are and the ratios of their concentrations and speeds;
off the ring, how many watched cells hold 3 movements or fewer and how far the modes'
directions are apart; and how far the bird's-eye flow turns from the ring's tangent at
each radius. An empty seed range (``--seeds 100 100``) stops there; ``--plot`` draws the
directions' differences per cell. The maps take about 5 minutes (each map from a
longer or re-recorded mapping run adds 3 to 15), the runs 4 to 5 minutes per variant,
with 2 workers on the machine of the README.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from crowdmap._files import save_figure
from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.experiments.navigation import (
    NavigationConfig,
    navigation_mapping_config,
    run_navigation,
)
from crowdmap.flowmap import FlowMap
from crowdmap.geometry import wrap_angle
from crowdmap.localization.localizer import FilterConfig
from crowdmap.sim.birdseye import BirdsEyeCamera
from crowdmap.sim.scene import load_scene
from matplotlib.figure import Figure
from scipy.stats import binomtest

PLANNERS = ("astar-shortest", "astar-social", "crowdplanner")
CENTRE = np.array([25.0, 25.0])  # the fountain's centre in the built-in scene, m
RING = (6.5, 14.5)  # the ring and its outer edge, m from the centre
NEAR = 2.0  # m: the people this close to the robot react to it most (README, "What still limits")


@dataclass(frozen=True)
class Variant:
    """A map (one of the names `build_maps` returns), the filter's motion noise, and
    whether the robot navigates on the map smoothed (`NavigationConfig.borrow_neighbours`)."""

    map: str
    alpha: float = FilterConfig().alpha[0]
    smoothed: bool = False


VARIANTS = {
    "robot": Variant("robot"),
    "robot, twice as long": Variant("robot, twice as long"),
    "robot, twice as long, smoothed": Variant("robot, twice as long", smoothed=True),
    "robot, four times as long, smoothed": Variant("robot, four times as long", smoothed=True),
    "birdseye": Variant("birdseye"),
    "birdseye on robot's cells": Variant("birdseye on robot's cells"),
    "birdseye in the ring": Variant("birdseye in the ring"),
    "birdseye off the ring": Variant("birdseye off the ring"),
    "robot, smoothed": Variant("robot", smoothed=True),
    "birdseye on robot's cells, smoothed": Variant("birdseye on robot's cells", smoothed=True),
    "within range, smoothed": Variant("within range", smoothed=True),
    "within range, four times as long, smoothed": Variant(
        "within range, four times as long", smoothed=True
    ),
    "within range, beyond 2 m, smoothed": Variant("within range, beyond 2 m", smoothed=True),
    "beyond range on robot's cells, smoothed": Variant(
        "beyond range on robot's cells", smoothed=True
    ),
    "tracker without noise, smoothed": Variant("tracker without noise", smoothed=True),
    "tracker without occlusion by people, smoothed": Variant(
        "tracker without occlusion by people", smoothed=True
    ),
    "tracker without occlusion by walls, smoothed": Variant(
        "tracker without occlusion by walls", smoothed=True
    ),
    "tracker without misses, smoothed": Variant("tracker without misses", smoothed=True),
    "tracker without noise, four times as long, smoothed": Variant(
        "tracker without noise, four times as long", smoothed=True
    ),
    "tracker without occlusion by people, four times as long, smoothed": Variant(
        "tracker without occlusion by people, four times as long", smoothed=True
    ),
    "alpha 0.001": Variant("robot", 0.001),
    "alpha 0.0005": Variant("robot", 0.0005),
}


#: The robot's tracker with one of its effects turned off (`crowdmap.sim.episode.SensorConfig`).
TRACKER_CHANGES: dict[str, dict[str, float | bool]] = {
    "tracker without noise": {"position_noise": 0.0},
    "tracker without occlusion by people": {"occlude_people": False},
    "tracker without occlusion by walls": {"occlude_static": False},
    "tracker without misses": {"detection_probability": 1.0},
}


def on_cells(flow_map: FlowMap, watched: np.ndarray, coverage: np.ndarray | None) -> FlowMap:
    """`flow_map` with its modes and counts cleared outside `watched` (rows, cols) and
    the given coverage: what it knows, only where another map knows anything."""
    gap = np.where(watched[..., None], 0.0, np.nan)
    assert flow_map.mode_kappa is not None and flow_map.mode_speed_std is not None  # filled
    return replace(
        flow_map,
        mode_angle=flow_map.mode_angle + gap,
        mode_speed=flow_map.mode_speed + gap,
        mode_weight=flow_map.mode_weight + gap,
        mode_count=np.where(watched[..., None], flow_map.mode_count, 0),
        cell_count=np.where(watched, flow_map.cell_count, 0),
        mode_kappa=flow_map.mode_kappa + gap,
        mode_speed_std=flow_map.mode_speed_std + gap,
        coverage=coverage,
    )


def mix(inside: FlowMap, outside: FlowMap, mask: np.ndarray) -> FlowMap:
    """The cells of `inside` where `mask` (rows, cols) holds, those of `outside` elsewhere
    (two maps on one grid)."""
    cells = mask[..., None]

    def pick(a: np.ndarray | None, b: np.ndarray | None, m: np.ndarray) -> np.ndarray:
        assert a is not None and b is not None  # FlowMap fills every optional layer
        return np.where(m, a, b)

    return replace(
        inside,
        mode_angle=pick(inside.mode_angle, outside.mode_angle, cells),
        mode_speed=pick(inside.mode_speed, outside.mode_speed, cells),
        mode_weight=pick(inside.mode_weight, outside.mode_weight, cells),
        mode_count=pick(inside.mode_count, outside.mode_count, cells),
        cell_count=pick(inside.cell_count, outside.cell_count, mask),
        mode_kappa=pick(inside.mode_kappa, outside.mode_kappa, cells),
        mode_speed_std=pick(inside.mode_speed_std, outside.mode_speed_std, cells),
        coverage=pick(inside.coverage, outside.coverage, mask),
    )


def from_centre(flow_map: FlowMap) -> tuple[np.ndarray, np.ndarray]:
    """Each cell centre's offset (dx, dy) from `CENTRE`, m, each shape (rows, cols)."""
    rows, cols = np.indices(flow_map.grid.shape)
    res, (x0, y0) = flow_map.grid.resolution, flow_map.grid.origin
    return x0 + (cols + 0.5) * res - CENTRE[0], y0 + (rows + 0.5) * res - CENTRE[1]


def in_ring(flow_map: FlowMap) -> np.ndarray:
    """Cells whose centres lie in `RING` (m from `CENTRE`), shape (rows, cols)."""
    radius = np.hypot(*from_centre(flow_map))
    ring: np.ndarray = (radius >= RING[0]) & (radius < RING[1])
    return ring


def build_maps(seed: int, cfg: NavigationConfig, names: set[str]) -> dict[str, FlowMap]:
    """The maps the variants `names` need (module docstring)."""
    scene = load_scene("fountain")
    # A mapping run's route comes from a first mapping run of the same length (the costly
    # part of a long map): made once per length and shared by every map of that length.
    configs: dict[int, MappingConfig] = {}

    def mapping_for(factor: int) -> MappingConfig:
        if factor not in configs:
            longer = replace(cfg, mapping_duration=factor * cfg.mapping_duration)
            configs[factor] = navigation_mapping_config(scene, seed, longer)
        return configs[factor]

    mapping = mapping_for(1)
    result = run_mapping(scene, seed, mapping)
    robot = result.robot_map
    maps = {"robot": robot, "birdseye": result.truth_map}
    cut = on_cells(result.truth_map, robot.watched, robot.coverage)
    ring = in_ring(robot)
    maps["birdseye on robot's cells"] = cut
    maps["birdseye in the ring"] = mix(cut, robot, ring)
    maps["birdseye off the ring"] = mix(robot, cut, ring)
    for factor, name in ((2, "robot, twice as long"), (4, "robot, four times as long")):
        if name in names:
            maps[name] = run_mapping(scene, seed, mapping_for(factor)).robot_map
    reach = cfg.episode.sensors.perception_range
    for factor, name in ((1, "within range"), (4, "within range, four times as long")):
        if name in names:  # the same episode again, recorded by an ideal tracker
            camera = BirdsEyeCamera(dt=1.0, around_robot=(0.0, reach))
            maps[name] = run_mapping(scene, seed, mapping_for(factor), camera=camera).truth_map
    if "within range, beyond 2 m" in names:  # the ideal tracker without the people nearest
        camera = BirdsEyeCamera(dt=1.0, around_robot=(NEAR, reach))
        maps["within range, beyond 2 m"] = run_mapping(
            scene, seed, mapping, camera=camera
        ).truth_map
    for name, change in TRACKER_CHANGES.items():
        for factor, suffix in ((1, ""), (4, ", four times as long")):
            if name + suffix in names:  # the same route and crowd, one tracker effect off
                base = mapping_for(factor)
                sensors = replace(base.episode.sensors, **change)
                episode = replace(base.episode, sensors=sensors)
                recorded = run_mapping(scene, seed, replace(base, episode=episode))
                maps[name + suffix] = recorded.robot_map
    if "beyond range on robot's cells" in names:
        camera = BirdsEyeCamera(dt=1.0, around_robot=(np.nextafter(reach, np.inf), np.inf))
        beyond = run_mapping(scene, seed, mapping, camera=camera).truth_map
        maps["beyond range on robot's cells"] = on_cells(beyond, robot.watched, robot.coverage)
    return maps


def compare_modes(maps: dict[str, FlowMap]) -> None:
    """Print the ring's cell-by-cell comparison of each robot map (and the ideal tracker's)
    with the bird's-eye one (module docstring)."""
    bird = maps["birdseye"]
    dx, dy = from_centre(bird)
    radius = np.hypot(dx, dy)
    ring = in_ring(bird)
    n_bird = bird.n_modes
    print(f"ring cells ({RING[0]:g}-{RING[1]:g} m from the centre), each robot map against the")
    print("bird's-eye one where both have one mode: direction difference (median, 90th")
    print("percentile), concentration and speed ratio (medians), movements per cell (median)")
    robots = ("robot", "robot, twice as long", "robot, four times as long", "within range")
    for name in [n for n in maps if n in robots or n.startswith("tracker without")]:
        robot = maps[name]
        # the ideal tracker's map records no watch time: compare it on the robot's cells
        looked = maps["robot"].watched if name == "within range" else robot.watched
        watched = ring & looked
        one = watched & (robot.n_modes == 1) & (n_bird == 1)
        diff = np.abs(wrap_angle(robot.mode_angle[..., 0] - bird.mode_angle[..., 0]))[one]
        kappa = (robot.mode_kappa[..., 0] / bird.mode_kappa[..., 0])[one]
        speed = (robot.mode_speed[..., 0] / bird.mode_speed[..., 0])[one]
        print(
            f"  {name}: {one.sum()} of {watched.sum()} watched cells; direction "
            f"{np.median(diff):.3f} / {np.percentile(diff, 90):.3f} rad; concentration "
            f"x{np.median(kappa):.2f}; speed x{np.median(speed):.2f}; movements "
            f"{np.median(robot.cell_count[watched]):.0f} (bird's-eye "
            f"{np.median(bird.cell_count[watched]):.0f})"
        )
        off = looked & ~ring
        moded = off & (robot.n_modes > 0) & (n_bird > 0)
        diff = np.abs(wrap_angle(robot.mode_angle[..., 0] - bird.mode_angle[..., 0]))[moded]
        sparse = np.mean(robot.cell_count[off] <= 3)
        print(
            f"    off the ring: {off.sum()} watched cells, {sparse:.0%} with 3 movements or fewer;"
            f" {moded.sum()} with a mode (median "
            f"{np.median(robot.cell_count[moded]):.0f} movements), direction "
            f"{np.median(diff):.3f} rad (median), over 0.1 rad in {np.mean(diff > 0.1):.0%}"
        )
    # a counter-clockwise ring's tangent points along the angle about the centre + pi / 2
    turn = wrap_angle(bird.mode_angle[..., 0] - np.arctan2(dy, dx) - np.pi / 2)
    edges = np.arange(RING[0], RING[1], 1.0)
    bands = (
        f"{lo:g}-{lo + 1:g} m {np.nanmean(turn[(radius >= lo) & (radius < lo + 1)]):+.3f}"
        for lo in edges
    )
    print("bird's-eye flow minus the counter-clockwise tangent, rad: " + ", ".join(bands))


def plot(maps: dict[str, FlowMap], path: Path) -> None:
    """Per cell, the angle between each robot map's first mode and the bird's-eye map's,
    where both have a mode, with the ring's bounds."""
    bird = maps["birdseye"]
    names = [n for n in ("robot", "robot, twice as long") if n in maps]
    fig = Figure(figsize=(4.6 * len(names) + 1.2, 4.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(names)))
    (x0, y0), (rows, cols) = bird.grid.origin, bird.grid.shape
    extent = (x0, x0 + cols * bird.grid.resolution, y0, y0 + rows * bird.grid.resolution)
    image = None
    for ax, name in zip(axes, names, strict=True):
        robot = maps[name]
        diff = np.abs(wrap_angle(robot.mode_angle[..., 0] - bird.mode_angle[..., 0]))
        image = ax.imshow(diff, origin="lower", extent=extent, vmin=0.0, vmax=0.3, cmap="magma")
        for r in RING:
            t = np.linspace(0.0, 2 * np.pi, 200)
            ax.plot(CENTRE[0] + r * np.cos(t), CENTRE[1] + r * np.sin(t), "c-", linewidth=0.7)
        per_cell = np.median(robot.cell_count[robot.watched])
        ax.set_title(f"{name}: median {per_cell:.0f} movements per watched cell", fontsize=10)
        ax.set_xlabel("x, m")
        ax.set_ylabel("y, m")
    assert image is not None
    fig.colorbar(image, ax=list(axes), label="direction difference from the bird's-eye map, rad")
    save_figure(fig, path, dpi=110)
    print(f"wrote {path}")


_MAPS: dict[str, FlowMap] = {}  # each worker's copy, from `_share`


def _share(maps: dict[str, FlowMap]) -> None:
    """Worker initializer: keep the maps for every run of this worker."""
    _MAPS.update(maps)


def drive(job: tuple[str, str, int]) -> tuple[str, str, int, bool, float]:
    """One CrowdLocalizer run: (variant, planner, seed, success, localization RMSE m)."""
    name, planner, seed = job
    variant = VARIANTS[name]
    cfg = replace(
        NavigationConfig(),
        filter=FilterConfig(alpha=(variant.alpha,) * 4),
        borrow_neighbours=variant.smoothed,
    )
    scene = load_scene("fountain")
    task = seed % len(scene.robot.tasks)
    run = run_navigation(scene, _MAPS[variant.map], "crowd", planner, task, seed, cfg)
    return name, planner, seed, run.success, float(run.metrics["localization_rmse"])


def main() -> None:
    """Build the maps, drive every variant, print the goals and median RMSE per planner."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=(100, 124), metavar=("FROM", "TO"))
    parser.add_argument("--mapping-seed", type=int, default=1100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--plot", type=Path, metavar="PNG", help="draw the modes' differences")
    args = parser.parse_args()
    names = list(dict.fromkeys(args.variants))
    needed = {VARIANTS[n].map for n in names}
    _MAPS.update(build_maps(args.mapping_seed, NavigationConfig(), needed | {"birdseye"}))
    compare_modes(_MAPS)
    if args.plot is not None:
        plot(_MAPS, args.plot)
    seeds = range(*args.seeds)
    if not seeds:
        return
    jobs = [(n, p, s) for n in names for p in PLANNERS for s in seeds]
    goals: dict[tuple[str, str], int] = {}
    rmse: dict[tuple[str, str], list[float]] = {}
    success: dict[tuple[str, str, int], bool] = {}
    # spawn, not fork: the core's thread pool does not survive a fork
    spawn = mp.get_context("spawn")
    with ProcessPoolExecutor(args.workers, spawn, _share, (_MAPS,)) as pool:
        for name, planner, seed, ok, err in pool.map(drive, jobs):
            goals[name, planner] = goals.get((name, planner), 0) + int(ok)
            rmse.setdefault((name, planner), []).append(err)
            success[name, planner, seed] = ok
    print(
        f"fountain, CrowdLocalizer, crowd seeds {seeds.start}-{seeds.stop - 1}, "
        f"maps from mapping seed {args.mapping_seed}: goals of {len(seeds)} "
        "(median localization RMSE, m)"
    )
    print(f"{'variant':40s} " + " ".join(f"{p:>18s}" for p in PLANNERS))
    for name in names:
        cells = (f"{goals.get((name, p), 0):3d} ({np.median(rmse[name, p]):.2f})" for p in PLANNERS)
        print(f"{name:40s} " + " ".join(f"{c:>18s}" for c in cells))
    # Runs change outcome both ways between variants (a different map or filter changes
    # every particle's weights, so a run's course diverges): pair them by run.
    first = names[0]
    for name in names[1:]:
        pairs = [(success[first, p, s], success[name, p, s]) for p in PLANNERS for s in seeds]
        won = sum(b and not a for a, b in pairs)
        lost = sum(a and not b for a, b in pairs)
        p_value = binomtest(won, won + lost).pvalue if won + lost else 1.0
        print(
            f"{name} against {first}: {won} runs won, {lost} lost (exact McNemar p {p_value:.2g})"
        )


if __name__ == "__main__":
    main()
