"""Cost of one particle-filter measurement update: flow-matching and lidar models.

Run from the repository root::

    python benchmarks/localizer_update.py

Times `FlowMatchingModel.log_likelihood` with 30 observed pedestrians (the default
``"mixture"`` score, n_eff included, and the angle-only ``"calibrated"`` score) and
`LikelihoodFieldModel.log_likelihood` with 60 beams (without beam skipping, and with it and
5 tracked people), each followed by
`ParticleFilter.update`, for 500, 5,000 and 100,000 particles, in one process on one core
(numpy, single-threaded; run with ``RAYON_NUM_THREADS=1`` to keep the kernels on one core
too). Prints microseconds per update and particle-observations per second. Targets: 500
particles x 30 observations under 0.2 ms (``"mixture"``: 0.5 ms); 100,000 under 100 ms.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.localization.particle_filter import ParticleFilter
from crowdmap.mapper import CrowdMapper
from crowdmap.sim.occupancy import occupancy_grid
from crowdmap.sim.scene import load_scene


def timed(fn, repeat: int) -> float:
    """Median seconds of `repeat` calls of fn() after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    """Print one line per model and particle count."""
    rng = np.random.default_rng(0)
    scene = load_scene("fountain")
    # A realistic map: every cell of the plaza with 1-3 flow directions.
    obs = np.column_stack(
        (
            rng.uniform(0, 50, (60_000, 2)),
            rng.uniform(0.5, 1.5, 60_000),
            rng.uniform(-np.pi, np.pi, 60_000),
        )
    )
    mapper = CrowdMapper(extent=scene.bounds).fit(obs)
    mapper.watch_cells(np.ones(mapper.grid.shape, bool), 600.0)
    flow_map = mapper.flow_map()
    mixture = FlowMatchingModel(flow_map)
    calibrated = FlowMatchingModel(flow_map, score="calibrated")
    grid, occupied = occupancy_grid(scene)
    angles = -np.pi + 2 * np.pi * np.arange(360) / 360
    lidar = LikelihoodFieldModel(grid, occupied, angles)  # beam skipping on (the default)
    lidar_plain = LikelihoodFieldModel(grid, occupied, angles, beam_skip=False)
    seen = np.column_stack(
        (rng.uniform(-4, 4, (30, 2)), np.ones(30), rng.uniform(-np.pi, np.pi, 30))
    )
    scan = rng.uniform(0.5, 9.5, 360)
    # 5 tracked people at the ends of beams 0, 72, ... (robot frame): 5 beams left out
    people = scan[::72, None] * np.column_stack((np.cos(angles[::72]), np.sin(angles[::72])))
    print("one measurement update (log-likelihood + ParticleFilter.update), median")
    print(f"{'model':26s} {'particles':>9s} {'us/update':>11s} {'particle-obs/s':>15s}")
    for n in (500, 5_000, 100_000):
        pf = ParticleFilter(n, seed=0)
        pf.initialize([25.0, 15.0, 0.3], std=(3.0, 3.0, 1.0))
        repeat = 200 if n <= 5_000 else 10
        for name, score, count in (
            ("flow mixture (30 ped.)", lambda p: mixture.log_likelihood(p, seen), 30),
            ("flow calibrated (30 ped.)", lambda p: calibrated.log_likelihood(p, seen), 30),
            ("lidar (60 beams)", lambda p: lidar_plain.log_likelihood(p, scan), 60),
            ("lidar +people +skip", lambda p: lidar.log_likelihood(p, scan, people), 60),
        ):

            def update(score=score, pf=pf) -> None:
                pf.update(score(pf.particles))

            seconds = timed(update, repeat)
            print(f"{name:26s} {n:9d} {seconds * 1e6:11.0f} {n * count / seconds:15.3g}")


if __name__ == "__main__":
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # --help only
    main()
