"""CrowdLocalizer on real crowds: every long walk of each ETH/UCY recording, several seeds.

Run from the repository root (recordings default to ../shared/data/eth_ucy)::

    python benchmarks/replay_study.py [DATA_ROOT] [--seeds 3] [--odometry-error 1] [--only default]

For each recording a map is built from the first 60 % of it; then every pedestrian who
walks at least `MIN_WALK` metres in the remaining 40 % becomes, in turn, the virtual robot
of `crowdmap.experiments.replay` (500 particles, the default wheel odometry
`OdometryNoise()` with every error std times ``--odometry-error``, 5 m perception).
Printed: mean RMSE (m) over tracks and seeds of pure odometry and of CrowdLocalizer with
several measurement-model settings, the default first.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from crowdmap import CrowdMapper, observations_from_tracks
from crowdmap.datasets import read_tracks
from crowdmap.experiments.replay import ReplayConfig, replay_localize
from crowdmap.localization.localizer import FilterConfig
from crowdmap.mapper import watch_recording
from crowdmap.sim.sensors import OdometryNoise

SCENES = {"hotel": 8.0, "zara01": 15.0, "zara02": 15.0}  # scene: MIN_WALK (m); hotel is small
SETTINGS = {
    "mixture (default)": ReplayConfig(),
    "mixture + presence": ReplayConfig(presence=True),
    "calibrated": ReplayConfig(score="calibrated"),
    "calibrated, empty neutral": ReplayConfig(score="calibrated", empty=1.0),
    "paper q, floor 0.2": ReplayConfig(score="paper"),
    "paper q, naive product": ReplayConfig(score="paper", floor=0.0),
    "mixture + recovery": ReplayConfig(filter=FilterConfig(recovery=(0.01, 0.2))),
}


def main() -> None:
    """Print one line per recording."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    parser.add_argument(
        "root", nargs="?", type=Path, default=here.parent / "shared" / "data" / "eth_ucy"
    )
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--odometry-error",
        type=float,
        default=1.0,
        help="scale of every odometry error std (10: an uncalibrated robot)",
    )
    parser.add_argument(
        "--only",
        nargs="+",
        default=None,
        help="run only the settings whose name contains one of these (e.g. default)",
    )
    args = parser.parse_args()
    noise = OdometryNoise().scaled(args.odometry_error)
    settings = {
        k: replace(c, odometry=noise)
        for k, c in SETTINGS.items()
        if args.only is None or any(part in k for part in args.only)
    }
    print(
        f"mean RMSE (m) over tracks x {args.seeds} seeds, odometry errors x{args.odometry_error:g}"
    )
    print(
        f"{'recording':9s} {'tracks':>6s} {'odometry':>9s} "
        + " ".join(f"{k:>26s}" for k in settings)
    )
    for scene, min_walk in SCENES.items():
        tracks = read_tracks(args.root / scene)
        split = float(tracks.t.min()) + 0.6 * tracks.duration
        mapper = CrowdMapper().fit(observations_from_tracks(tracks, until=split))
        watch_recording(mapper, tracks, until=split)
        flow_map = mapper.flow_map()
        walkers = [
            pid
            for pid, t, xy in tracks.split()
            if np.count_nonzero(t >= split) > 10
            and np.sum(np.hypot(*np.diff(xy[t >= split], axis=0).T)) >= min_walk
        ]
        odometry, crowd = [], {k: [] for k in settings}
        for pid in walkers:
            for seed in range(args.seeds):
                for name, config in settings.items():
                    result = replay_localize(tracks, flow_map, split, pid, config, seed)
                    crowd[name].append(result.errors("crowd")["rmse"])
                odometry.append(result.errors("odometry")["rmse"])
        print(
            f"{scene:9s} {len(walkers):6d} {np.mean(odometry):9.2f} "
            + " ".join(f"{np.mean(v):26.2f}" for v in crowd.values())
        )


if __name__ == "__main__":
    main()
