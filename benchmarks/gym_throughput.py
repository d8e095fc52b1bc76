"""Steps per second of the gymnasium environment, alone and in a vector of two.

Run from the repository root (after ``pip install -e ".[gym]"``)::

    python benchmarks/gym_throughput.py [--scene canteen] [--steps 2000]

Times, in one run: the bare episode (`CrowdEpisode.step` with a constant command, the
simulator alone: the reference), one `CrowdNavEnv` (ground-truth pose, the default
observation), the same with lidar and path, and `gymnasium.vector.AsyncVectorEnv` of one
and of two environments (one per core of a 2-core machine; the steps of all its
environments together, per second). Episodes that end are reset (a new seed each). Prints
steps per second and each row's ratio to the bare episode.
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np
from crowdmap.gym import ENV_ID, CrowdNavEnv
from crowdmap.sim.episode import CrowdEpisode
from crowdmap.sim.scene import load_scene

ACTION = np.array([0.5, 0.05], np.float32)  # forward, drifting left: meets people


def bare(scene: str, steps: int) -> float:
    """Steps/s of the episode alone."""
    episode = CrowdEpisode(load_scene(scene), lidar=False)
    episode.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        episode.step(ACTION)
    return steps / (time.perf_counter() - start)


def single(scene: str, steps: int, **options: object) -> float:
    """Steps/s of one environment."""
    env = CrowdNavEnv(scene, **options)  # type: ignore[arg-type]
    env.reset(seed=0)
    start = time.perf_counter()
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(ACTION)
        if terminated or truncated:
            env.reset(seed=k + 1)
    return steps / (time.perf_counter() - start)


def vector(scene: str, steps: int, n: int) -> float:
    """Steps/s of all the environments of an AsyncVectorEnv of `n` together (it resets
    ended ones)."""
    envs = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make(ENV_ID, scene=scene) for _ in range(n)]
    )
    try:
        envs.reset(seed=list(range(n)))
        actions = np.repeat(ACTION[None], n, axis=0)
        start = time.perf_counter()
        for _ in range(steps):
            envs.step(actions)
        return n * steps / (time.perf_counter() - start)
    finally:
        envs.close()


def main() -> None:
    """Time every row and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="canteen")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    reference = bare(args.scene, args.steps)
    rows = [
        ("episode alone (CrowdEpisode.step)", reference),
        ("CrowdNavEnv, default observation", single(args.scene, args.steps)),
        ("CrowdNavEnv, + lidar and path", single(args.scene, args.steps, lidar=True, path=True)),
        ("AsyncVectorEnv of 1", vector(args.scene, args.steps, 1)),
        ("AsyncVectorEnv of 2, both together", vector(args.scene, args.steps // 2, 2)),
    ]
    print(f"{args.scene}, {args.steps} steps of 0.1 s")
    print(f"| {'run':40s} | {'steps/s':>8s} | {'x episode':>9s} |")
    for name, rate in rows:
        print(f"| {name:40s} | {rate:8.0f} | {rate / reference:9.2f} |")


if __name__ == "__main__":
    main()
