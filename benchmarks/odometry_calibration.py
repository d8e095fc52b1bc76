"""Calibration of the simulated wheel odometry against the paper's pure-odometry row.

Run from the repository root::

    python benchmarks/odometry_calibration.py [--seeds 100-109]

The robot's true patrol trajectories do not depend on the odometry (it only reads them), so
each scene's 300 s patrol episode is run once per seed, without lidar, and its true poses are
cached (``--cache``, default the system's temporary folder, as
``odom_truth_<scene>_<seed>.npy``). Odometry is then
simulated offline on those trajectories exactly as `CrowdEpisode` does it: the robot's wheel
axis, the episode's own odometry random stream, the odometry placed at the true start pose.
Printed per scene: the paper's odometry MSE (m², Table 1) and the mean ± std over seeds of
the odometry MSE over the 300 s; then the same with only the random or only the systematic
errors, and with the odometry integrated at 0.1 s and at 1 s steps (scored at the same
1 s instants both ways; `DRAWS` noise draws per trajectory on their own streams, mean ± its
standard error).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from crowdmap.experiments.localization import PAPER_MSE
from crowdmap.geometry import angle_difference
from crowdmap.metrics import position_errors
from crowdmap.sim.episode import CrowdEpisode, EpisodeConfig, _streams
from crowdmap.sim.patrol import Patrol
from crowdmap.sim.scene import load_scene
from crowdmap.sim.sensors import OdometryNoise, WheelOdometry
from numpy.typing import NDArray

SCENES = ("fountain", "canteen", "conference")
DURATION = 300.0  # s, the paper's localization runs
DRAWS = 10  # noise draws per trajectory for the step-rate comparison


def true_patrol(scene_name: str, seed: int, cache: Path) -> NDArray[np.float64]:
    """True robot poses (T + 1, 3) of one patrol episode, start included (cached)."""
    path = cache / f"odom_truth_{scene_name}_{seed}.npy"
    if path.exists():
        return np.load(path)
    scene = load_scene(scene_name)
    episode = CrowdEpisode(scene, lidar=False)
    _, truth = episode.reset(seed=seed)
    patrol = Patrol(scene.robot.patrol or [s[:2] for s in scene.robot.starts])
    poses = [truth.robot_pose]
    for _ in range(round(DURATION / episode.dt)):
        _, truth = episode.step(patrol.command(truth.robot_pose))
        poses.append(truth.robot_pose)
    out = np.asarray(poses)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, out)
    return out


def odometry_track(
    truth: NDArray[np.float64],
    noise: OdometryNoise,
    seed: int,
    every: int = 1,
    rng: np.random.Generator | None = None,
) -> NDArray[np.float64]:
    """The odometry (T + 1, 3) of episode `seed` on `truth`, as `CrowdEpisode` makes it.

    With ``every > 1`` the odometry sees only every `every`-th true pose (a slower step
    rate) and the result has ``T // every + 1`` rows. `rng` replaces the episode's
    odometry stream (for extra noise draws on the same trajectory).
    """
    wheel_base = EpisodeConfig().engine.wheel_axis
    odo = WheelOdometry(noise, wheel_base=wheel_base, rng=rng or _streams(seed)[2])
    sub = truth[::every]
    out = np.empty_like(sub)
    odo.reset(sub[0])
    out[0] = odo.update(sub[0], sub[0])  # the episode's reading at reset
    for k in range(1, len(sub)):
        out[k] = odo.update(sub[k - 1], sub[k])
    return out


def mse(estimate: NDArray[np.float64], truth: NDArray[np.float64]) -> float:
    """Mean squared position error over the steps after the start (the Table 1 metric)."""
    return float(np.mean(position_errors(estimate[1:], truth[1:]) ** 2))


def main() -> None:
    """Print the calibration table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="100-109", help="first-last, inclusive")
    parser.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()))
    defaults = OdometryNoise()
    for f in dataclasses.fields(OdometryNoise):
        parser.add_argument(
            f"--{f.name.replace('_', '-')}", type=float, default=getattr(defaults, f.name)
        )
    args = parser.parse_args()
    first, last = (int(v) for v in args.seeds.split("-"))
    seeds = range(first, last + 1)
    noise = OdometryNoise(
        **{f.name: getattr(args, f.name) for f in dataclasses.fields(OdometryNoise)}
    )
    variants = {
        "defaults": noise,
        "random only": dataclasses.replace(
            noise, scale_std=0.0, diameter_ratio_std=0.0, wheel_base_std=0.0
        ),
        "systematic only": dataclasses.replace(noise, k_left=0.0, k_right=0.0),
    }
    print(f"odometry noise: {noise}")
    print(f"seeds {first}-{last}, {DURATION:g} s patrols; odometry MSE (m²), mean ± std over seeds")
    print()
    print(
        "| scene | path (m) | paper | "
        + " | ".join(variants)
        + " | 0.1 s steps (± s.e.) | 1 s steps (± s.e.) |"
    )
    print("|---|---|---|" + "---|" * (len(variants) + 2))
    finals: dict[str, tuple[float, float, float, float]] = {}
    for scene in SCENES:
        truths = [true_patrol(scene, s, args.cache) for s in seeds]
        path = np.mean([np.sum(np.hypot(*np.diff(t[:, :2], axis=0).T)) for t in truths])
        cells = []
        for name, variant in variants.items():
            tracks = [odometry_track(t, variant, s) for t, s in zip(truths, seeds, strict=True)]
            v = np.array([mse(o, t) for o, t in zip(tracks, truths, strict=True)])
            cells.append(f"{v.mean():.2f} ± {v.std(ddof=1):.2f}")
            if name == "defaults":
                end = np.array(
                    [position_errors(o, t)[-1] for o, t in zip(tracks, truths, strict=True)]
                )
                turn = [
                    abs(angle_difference(o[-1, 2], t[-1, 2]))
                    for o, t in zip(tracks, truths, strict=True)
                ]
                finals[scene] = (path, end.mean(), end.std(ddof=1), np.degrees(np.mean(turn)))
        # step rate: DRAWS noise draws per trajectory, on independent streams
        fine, coarse = [], []
        for t, s in zip(truths, seeds, strict=True):
            for j in range(DRAWS):
                rng = np.random.default_rng([s, j, 1])
                fine.append(mse(odometry_track(t, noise, s, rng=rng)[::10], t[::10]))
                rng = np.random.default_rng([s, j, 10])
                coarse.append(mse(odometry_track(t, noise, s, every=10, rng=rng), t[::10]))
        for v in (np.array(fine), np.array(coarse)):
            cells.append(f"{v.mean():.2f} ± {v.std(ddof=1) / np.sqrt(v.size):.2f}")
        paper = PAPER_MSE[scene]["odometry"]
        print(f"| {scene} | {path:.0f} | {paper:.2f} | " + " | ".join(cells) + " |")
    print()
    print("At the defaults, after the 300 s (mean over seeds):")
    print()
    print(
        "| scene | path (m) | final position error (m) | of the path | final heading error (deg) |"
    )
    print("|---|---|---|---|---|")
    for scene, (path, end, end_std, turn) in finals.items():
        print(
            f"| {scene} | {path:.0f} | {end:.2f} ± {end_std:.2f} | "
            f"{100 * end / path:.1f} % | {turn:.1f} |"
        )


if __name__ == "__main__":
    main()
