"""Does each built-in scene's crowd keep its density and keep moving?

Run from the repository root::

    python benchmarks/crowd_health.py [--duration 300] [--seed 0]

For each scene, one episode with the robot standing at its first start: the density inside
the bounds (min and max over the run, against the scene's target), the crowd's mean speed,
how many people stood still (speed < 0.1 m/s) for 5 s or more in a row, and how many
were replaced by a newcomer after standing still for `STUCK_AFTER` (10 s): the crowd's
jam recovery (see `crowdmap.sim.crowd`); replacements per minute should stay rare.
"""

from __future__ import annotations

import argparse

import numpy as np
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig
from crowdmap.sim.navground_adapter import EngineConfig
from crowdmap.sim.scene import builtin_scenes, load_scene

STILL = 0.1  # m/s


def main() -> None:
    """Print one line per scene."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--pedestrian-range",
        type=float,
        default=None,
        help="pedestrians' avoidance range, m (default: the engine's)",
    )
    parser.add_argument("--scenes", nargs="*", default=None, help="default: all built-in")
    args = parser.parse_args()
    engine = (
        EngineConfig()
        if args.pedestrian_range is None
        else EngineConfig(pedestrian_sensing_range=args.pedestrian_range)
    )
    print(f"{args.duration:g} s per scene, seed {args.seed}")
    print(
        f"{'scene':12s} {'target':>7s} {'density min..max':>17s} {'speed':>6s} "
        f"{'still>=5s':>9s} {'replaced':>9s} {'per min':>8s}"
    )
    for name in args.scenes or builtin_scenes():
        scene = load_scene(name)
        episode = CrowdEpisode(scene, EpisodeConfig(engine=engine))
        _, truth = episode.reset(seed=args.seed)
        x0, y0, x1, y1 = scene.bounds
        still = np.zeros(scene.n_pedestrians)
        ever = np.zeros(scene.n_pedestrians, dtype=bool)
        densities, speeds = [], []
        for _ in range(round(args.duration / episode.dt)):
            _, truth = episode.step([0.0, 0.0])
            inside = (
                (truth.xy[:, 0] >= x0)
                & (truth.xy[:, 0] <= x1)
                & (truth.xy[:, 1] >= y0)
                & (truth.xy[:, 1] <= y1)
            )
            densities.append(inside.sum() / scene.area)
            speed = np.linalg.norm(truth.velocity, axis=1)
            speeds.append(speed.mean())
            still = np.where(speed < STILL, still + episode.dt, 0.0)
            ever |= still >= 5.0
        replaced = episode.crowd.n_replaced
        print(
            f"{name:12s} {scene.density:7.3f} {min(densities):8.3f}..{max(densities):.3f} "
            f"{np.mean(speeds):6.2f} {int(ever.sum()):9d} {replaced:9d} "
            f"{replaced / (args.duration / 60):8.2f}"
        )


if __name__ == "__main__":
    main()
