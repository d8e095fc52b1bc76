"""Simulation throughput: navground alone versus the full crowdmap episode, per scene.

Run from the repository root::

    python benchmarks/sim_throughput.py [--duration 30] [--repeat 3] [--seed 0]

For each built-in scene, in one process and on one core (navground steps on one thread):

(a) engine: the episode's own crowd (same seed), steered by the same route logic, stepping
    the navground world with nothing else (no robot sensors, no tracker, no mapping);
(b) episode: `CrowdEpisode.step` with the robot patrolling, its tracker, lidar and
    odometry, 1 s robot-frame observations and online `CrowdMapper` fusion (the mapping
    experiment's loop, without its periodic scoring).

Prints simulated seconds per wall second for both (medians of alternating runs) and
crowdmap's overhead on top of the engine. Targets: episode >= 25x real time on fountain;
overhead <= 50 %.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from crowdmap.mapper import CrowdMapper
from crowdmap.observations import LocalObservations, robot_to_world_observations
from crowdmap.sim.episode import CrowdEpisode
from crowdmap.sim.patrol import Patrol
from crowdmap.sim.scene import builtin_scenes, load_scene


def engine_only(name: str, duration: float, seed: int) -> float:
    """Simulated seconds per wall second of navground with crowdmap's route logic only,
    from the very crowd the episode starts with (same seed)."""
    episode = CrowdEpisode(load_scene(name))
    episode.reset(seed=seed)
    engine, crowd, dt = episode.engine, episode.crowd, episode.dt
    steps = round(duration / dt)
    began = time.perf_counter()
    for _ in range(steps):
        positions, velocities, _ = engine.states()
        targets, respawned, spots = crowd.targets(positions, velocities, dt)
        engine.teleport(respawned, spots)
        engine.set_targets(targets)
        engine.step()
    return duration / (time.perf_counter() - began)


def full_episode(name: str, duration: float, seed: int) -> float:
    """Simulated seconds per wall second of the whole robot episode with online mapping."""
    scene = load_scene(name)
    episode = CrowdEpisode(scene)
    _, truth = episode.reset(seed=seed)
    patrol = Patrol(scene.robot.patrol or [s[:2] for s in scene.robot.starts])
    local = LocalObservations()
    mapper = CrowdMapper(extent=scene.bounds)
    steps = round(duration / episode.dt)
    poses = np.empty((steps + 1, 3))
    poses[0] = truth.robot_pose
    pending = []
    start = time.perf_counter()
    for k in range(1, steps + 1):
        obs, truth = episode.step(patrol.command(truth.robot_pose))
        poses[k] = truth.robot_pose
        t0, local_obs = local.add(obs.time, obs.track_ids, obs.track_xy, obs.odometry)
        if local_obs.size:
            at = poses[np.rint(t0 / episode.dt).astype(np.int64)]
            pending.append(robot_to_world_observations(local_obs, at))
        if k % 10 == 0 and pending:
            mapper.partial_fit(np.concatenate(pending))
            pending.clear()
        if k % 100 == 0:
            mapper.flow_map()
    return duration / (time.perf_counter() - start)


def main() -> None:
    """Print both rates per scene and the overhead."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=3, help="alternating runs per side")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(
        f"{args.duration:g} simulated s per run, engine and episode alternating "
        f"{args.repeat} times (median), dt = 0.1 s, one core"
    )
    print(
        f"{'scene':12s} {'people':>6s} {'engine (x rt)':>14s} {'episode (x rt)':>15s} "
        f"{'overhead':>9s}"
    )
    for name in builtin_scenes():
        people = load_scene(name).n_pedestrians
        # Alternate the two so that a slow spell of a noisy machine hits both alike.
        rates = [
            (
                engine_only(name, args.duration, args.seed),
                full_episode(name, args.duration, args.seed),
            )
            for _ in range(args.repeat)
        ]
        engine = float(np.median([r[0] for r in rates]))
        episode = float(np.median([r[1] for r in rates]))
        overhead = engine / episode - 1.0
        print(f"{name:12s} {people:6d} {engine:14.1f} {episode:15.1f} {overhead:9.0%}")


if __name__ == "__main__":
    main()
