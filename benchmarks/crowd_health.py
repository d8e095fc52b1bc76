"""Does each built-in scene's crowd keep its density and keep moving?

Run from the repository root::

    python benchmarks/crowd_health.py [--duration 300] [--seed 0] [--window S]

For each scene, one episode with the robot standing at its first start: the density inside
the bounds (min and max over the run, against the scene's target), the crowd's mean speed,
how many people stood still (speed < 0.1 m/s) for 5 s or more in a row, and how many
were replaced by a newcomer after standing still for `STUCK_AFTER` (10 s): the crowd's
jam recovery (see `crowdmap.sim.crowd`); replacements per minute should stay rare.

Contacts between pedestrians (discs touching, as a robot's collision with a person is
counted; contacts with geometry are left out): how often a person starts touching
another, per person and minute, and the share of person-windows without any contact. A
"person" is a slot of the crowd (a newcomer takes the slot of the walker it replaces); a
window lasts as long as the robot needs for the scene's average task at its top speed
(its straight-line length over the speed: a lower bound on a run's duration), or
``--window`` seconds. That share is what the crowd's own members achieve in the test the
navigation experiment sets the robot (no contact for the length of a run).
"""

from __future__ import annotations

import argparse

import numpy as np
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig
from crowdmap.sim.navground_adapter import EngineConfig
from crowdmap.sim.scene import Scene, builtin_scenes, load_scene

STILL = 0.1  # m/s


def task_seconds(scene: Scene) -> float:
    """The robot's time for the scene's average task, s: its straight-line length at the
    robot's top speed (a lower bound on a navigation run's duration)."""
    lengths = [np.hypot(t.goal[0] - t.start[0], t.goal[1] - t.start[1]) for t in scene.robot.tasks]
    return float(np.mean(lengths)) / scene.robot.max_speed


def contact_free_share(onsets: list[list[float]], duration: float, window: float) -> float:
    """Share of (person, window) pairs with no contact onset: each person's time from 0 to
    `duration` s is cut into whole windows of `window` s; `onsets` lists each person's
    contact start times, s."""
    starts = np.arange(0.0, duration - window + 1e-9, window)
    if not len(starts):
        return float("nan")
    clean = 0
    for times in onsets:
        t = np.asarray(times)
        hit = ((t[None, :] >= starts[:, None]) & (t[None, :] < starts[:, None] + window)).any(1)
        clean += int((~hit).sum())
    return clean / (len(onsets) * len(starts))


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
    parser.add_argument(
        "--window",
        type=float,
        default=None,
        help="contact-free window, s (default: each scene's average task at top speed)",
    )
    args = parser.parse_args()
    engine = (
        EngineConfig()
        if args.pedestrian_range is None
        else EngineConfig(pedestrian_sensing_range=args.pedestrian_range)
    )
    print(f"{args.duration:g} s per scene, seed {args.seed}")
    print(
        f"{'scene':12s} {'target':>7s} {'density min..max':>17s} {'speed':>6s} "
        f"{'still>=5s':>9s} {'replaced':>9s} {'per min':>8s} {'contacts/person-min':>19s} "
        f"{'window':>6s} {'contact-free':>12s}"
    )
    for name in args.scenes or builtin_scenes():
        scene = load_scene(name)
        episode = CrowdEpisode(scene, EpisodeConfig(engine=engine))
        _, truth = episode.reset(seed=args.seed)
        x0, y0, x1, y1 = scene.bounds
        still = np.zeros(scene.n_pedestrians)
        ever = np.zeros(scene.n_pedestrians, dtype=bool)
        densities, speeds = [], []
        onsets: list[list[float]] = [[] for _ in range(scene.n_pedestrians)]
        touching: set[tuple[int, int]] = set()
        for _ in range(round(args.duration / episode.dt)):
            _, truth = episode.step([0.0, 0.0])
            now = {(int(i), int(j)) for i, j in episode.engine.pedestrian_contacts}
            for pair in now - touching:
                for person in pair:
                    onsets[person].append(truth.time)
            touching = now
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
        per_minute = sum(map(len, onsets)) / (scene.n_pedestrians * args.duration / 60)
        window = task_seconds(scene) if args.window is None else args.window
        print(
            f"{name:12s} {scene.density:7.3f} {min(densities):8.3f}..{max(densities):.3f} "
            f"{np.mean(speeds):6.2f} {int(ever.sum()):9d} {replaced:9d} "
            f"{replaced / (args.duration / 60):8.2f} {per_minute:19.3f} "
            f"{window:5.0f}s {contact_free_share(onsets, args.duration, window):12.3f}"
        )


if __name__ == "__main__":
    main()
