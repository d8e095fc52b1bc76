"""Does AMCL keep the robot's place when it drives round the fountain?

Run from the repository root::

    python benchmarks/amcl_fountain.py [--seeds 100 116] [--bare]

AMCL + A* (shortest) in the fountain, the navigation experiment's runs on crowd seeds
100 to 115 (not the reported 0-49) of tasks 0-2, whose paths pass close to the fountain,
where the rest of the map is beyond the lidar's 10 m or hidden by the crowd (task 3, the
one task that never ended off goal in the reported runs with the lidar model's earlier
distances to filled obstacles, is left out). Next to a round obstacle a scan fixes the
distance to it and the heading relative to it, but not where around it the robot is, so
any bias of
the filter shows as a drift along the fountain. Per run: how it ended, AMCL's largest and
final position error, dead reckoning's final error on the same odometry, and the angle
about the fountain by which the estimate was ahead of the truth (in the direction the
robot drove round it) at AMCL's largest error.

``--bare`` runs the same tasks in the fountain with its other obstacles (planters, lamps)
and its people taken out (one far-away walker is kept, as a scene needs a group): only
the fountain and the plaza's walls are left, so the scan can place the robot only
relative to the fountain, and AMCL should do about as well as dead reckoning.

The flow map of the mapping run (seed 1100) is built first; A* (shortest) does not use it.
"""

from __future__ import annotations

import argparse
from importlib.resources import files

import numpy as np
import yaml
from crowdmap.experiments.navigation import NavigationConfig, mapping_stage, run_navigation
from crowdmap.geometry import wrap_angle
from crowdmap.sim.scene import Scene, load_scene, parse_scene

CENTRE = np.array([25.0, 25.0])  # the fountain's centre in the built-in scene


def bare_fountain() -> Scene:
    """The fountain scene without planters, lamps and crowd (one walker in a corner)."""
    spec = yaml.safe_load((files("crowdmap.sim") / "scenes" / "fountain.yaml").read_text())
    spec["obstacles"] = [o for o in spec["obstacles"] if o["name"] == "fountain"]
    spec["pedestrians"] = [
        {"name": "corner", "count": 1, "route": {"loop": [[2, 48], [2.01, 48]], "width": 0}}
    ]
    return parse_scene(yaml.safe_dump(spec), "fountain (bare)")


def ahead_angle(truth: np.ndarray, estimate: np.ndarray, i: int) -> float:
    """The estimate's angle about the fountain minus the truth's at step `i`, rad,
    signed so that positive is ahead in the direction the robot drove round it."""
    a_true = np.unwrap(np.arctan2(truth[:, 1] - CENTRE[1], truth[:, 0] - CENTRE[0]))
    a_est = np.arctan2(estimate[i, 1] - CENTRE[1], estimate[i, 0] - CENTRE[0])
    travel = np.sign(a_true[-1] - a_true[0])
    return float(travel * wrap_angle(a_est - a_true[i]))


def dead_reckoning_error(truth: np.ndarray, odometry: np.ndarray) -> float:
    """Final position error of the odometry, moved rigidly to start at the true pose, m."""
    turn = truth[0, 2] - odometry[0, 2]
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    xy = (odometry[-1, :2] - odometry[0, :2]) @ rot.T + truth[0, :2]
    return float(np.hypot(*(xy - truth[-1, :2])))


def main() -> None:
    """Print one line per run, then the totals."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=(100, 116), metavar=("FROM", "TO"))
    parser.add_argument("--bare", action="store_true", help="only the fountain, no people")
    args = parser.parse_args()
    cfg = NavigationConfig()
    flow_map = mapping_stage(load_scene("fountain"), 1100, cfg)
    scene = bare_fountain() if args.bare else load_scene("fountain")
    print("seed task  end               AMCL max / final  dead reckoning  ahead (rad)")
    goals = runs = 0
    for seed in range(*args.seeds):
        task = seed % len(scene.robot.tasks)
        if task == 3:
            continue
        odometry: list[np.ndarray] = []
        run = run_navigation(
            scene,
            flow_map,
            "amcl",
            "astar-shortest",
            task,
            seed,
            cfg,
            on_step=lambda step, log=odometry: log.append(step.odometry),
        )
        # the run's poses start at the start pose, the steps' odometry one step later
        truth = run.truth[1:]
        err = np.hypot(*(run.truth[:, :2] - run.estimate[:, :2]).T)
        worst = int(np.argmax(err))
        print(
            f"{seed:4d} {task:4d}  {run.reason:16s}  {err.max():5.2f} / {err[-1]:5.2f} m"
            f"  {dead_reckoning_error(truth, np.asarray(odometry)):10.2f} m"
            f"  {ahead_angle(run.truth, run.estimate, worst):+10.3f}"
        )
        goals += run.success
        runs += 1
    print(f"goals {goals} of {runs}")


if __name__ == "__main__":
    main()
