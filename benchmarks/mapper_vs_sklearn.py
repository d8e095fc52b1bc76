"""Per-cell K-means + elbow rule: scikit-learn loop vs crowdmap's batched Rust core.

Run from the repository root (after ``pip install -e .``)::

    python benchmarks/mapper_vs_sklearn.py --cells 2000 --seed 0 --n-init 3

What it measures, in one run on the same synthetic velocity vectors:

1. scikit-learn: a Python loop over cells; in each cell ``KMeans(n_clusters=K,
   init="k-means++", n_init=N_INIT, max_iter=100, random_state=seed)`` for K = 1, 2, ...,
   stopping as soon as the elbow rule of `crowdmap.mapper.select_k` is decided (so it fits
   only the K it needs); K = 1 is computed in closed form on both sides. One timed pass,
   after one untimed warm-up fit.
2. crowdmap: one `crowdmap._core.kmeans_cells` call over all cells, which applies the same
   elbow rule inside the Rust core and likewise stops each cell at its elbow. Median of
   ``--repeat`` timed runs after one warm-up.
   Also timed: the full ``CrowdMapper(...).fit(obs).flow_map()`` path on observations
   [x, y, l, theta] built from the same vectors (informational; the headline ratio is the
   clustering one).

It prints both times, their ratio, the total WSS of the chosen K in each (which must agree
within 1 %: PASS/FAIL, exit status 1 on FAIL) and the chosen-K histograms. With
``--sklearn-cells M`` scikit-learn runs on the first M cells only; its time is extrapolated
per cell to all cells, and WSS and histograms are compared on those M cells.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from crowdmap import CrowdMapper, _core
from crowdmap.mapper import select_k
from numpy.typing import NDArray
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_info, threadpool_limits

SPEED = 1.2  # m/s, mean walking speed of every flow
SPEED_SD = 0.2  # m/s
ANGLE_SD = 0.2  # rad, spread of headings around a flow's direction
MIN_SEPARATION = np.pi / 4  # rad, smallest angle between two flows of one cell
MIN_SPEED = 0.3  # m/s; speeds are clipped here, above CrowdMapper's min_speed = 0.2
TOLERANCE = 0.01  # allowed relative difference of the total WSS

T = TypeVar("T")


@dataclass(frozen=True)
class Cells:
    """Synthetic cells: cell ``c`` owns ``velocity[offsets[c]:offsets[c + 1]]``."""

    velocity: NDArray[np.float64]  # (N, 2), m/s
    offsets: NDArray[np.int64]  # (C + 1,)
    seeds: NDArray[np.uint64]  # (C,), one K-means seed per cell (< 2**32 for sklearn)
    n_flows: NDArray[np.int64]  # (C,), true number of flow directions
    rows: NDArray[np.int64]  # (C,), grid row of each cell
    cols: NDArray[np.int64]  # (C,), grid column of each cell

    @property
    def n_cells(self) -> int:
        return int(self.seeds.size)

    @property
    def counts(self) -> NDArray[np.int64]:
        return np.diff(self.offsets)


def _headings(rng: np.random.Generator, k: int) -> NDArray[np.float64]:
    """k flow directions at least MIN_SEPARATION apart (rejection sampling)."""
    while True:
        h = rng.uniform(-np.pi, np.pi, size=k)
        gaps = np.abs(np.angle(np.exp(1j * (h[:, None] - h[None, :]))))
        if k == 1 or gaps[np.triu_indices(k, 1)].min() >= MIN_SEPARATION:
            return h


def make_cells(n_cells: int, rng: np.random.Generator) -> Cells:
    """Cells with 20..100 velocity vectors each, from a mixture of 1..3 flows."""
    counts = rng.integers(20, 101, size=n_cells)
    n_flows = rng.integers(1, 4, size=n_cells)
    chunks = []
    for n, k in zip(counts, n_flows, strict=True):
        heading = _headings(rng, int(k))
        weights = rng.dirichlet(np.full(k, 2.0))
        flow = rng.choice(k, size=n, p=weights)
        angle = heading[flow] + rng.normal(0.0, ANGLE_SD, size=n)
        speed = np.maximum(rng.normal(SPEED, SPEED_SD, size=n), MIN_SPEED)
        chunks.append(np.column_stack((speed * np.cos(angle), speed * np.sin(angle))))
    offsets = np.zeros(n_cells + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(counts)
    side = int(np.ceil(np.sqrt(n_cells)))
    index = np.arange(n_cells, dtype=np.int64)
    return Cells(
        velocity=np.ascontiguousarray(np.concatenate(chunks)),
        offsets=offsets,
        seeds=rng.integers(0, 2**32, size=n_cells, dtype=np.uint64),
        n_flows=n_flows.astype(np.int64),
        rows=index // side,
        cols=index % side,
    )


def make_observations(
    cells: Cells, rng: np.random.Generator, resolution: float, dt: float
) -> NDArray[np.float64]:
    """Observations [x, y, l, theta] starting inside their cells, l = speed * dt."""
    cell_of_point = np.repeat(np.arange(cells.n_cells), cells.counts)
    n = cell_of_point.size
    x = (cells.cols[cell_of_point] + rng.uniform(0.05, 0.95, size=n)) * resolution
    y = (cells.rows[cell_of_point] + rng.uniform(0.05, 0.95, size=n)) * resolution
    speed = np.hypot(cells.velocity[:, 0], cells.velocity[:, 1])
    theta = np.arctan2(cells.velocity[:, 1], cells.velocity[:, 0])
    return np.column_stack((x, y, speed * dt, theta))


def _elbow_sklearn(
    points: NDArray[np.float64],
    seed: int,
    max_k: int,
    n_init: int,
    max_iter: int,
    selection: str,
    wss_threshold: float,
    min_wss_drop: float,
) -> tuple[int, NDArray[np.float64]]:
    """`select_k`'s rule for one cell, fitting K = 1, 2, ... only until it is decided.

    Returns the chosen K and the WSS per K (NaN for K not fitted).
    """
    n = points.shape[0]
    wss = np.full(max_k, np.nan)
    previous = np.nan
    for k in range(1, max_k + 1):
        if k > n:  # K unavailable: keep K - 1
            return k - 1, wss
        if k == 1:  # closed form, as in crowdmap's core: no KMeans call for one cluster
            wss[0] = float(np.sum((points - points.mean(axis=0)) ** 2))
        else:
            km = KMeans(
                n_clusters=k,
                init="k-means++",
                n_init=n_init,
                max_iter=max_iter,
                random_state=seed,
            ).fit(points)
            wss[k - 1] = float(km.inertia_)
        score = wss[k - 1] / n if selection == "mean" else wss[k - 1]
        if k > 1 and score > (1 - min_wss_drop) * previous:  # no marked drop: keep K - 1
            return k - 1, wss
        if score < wss_threshold:
            return k, wss
        previous = score
    return max_k, wss


def run_sklearn(
    cells: Cells, subset: int, args: argparse.Namespace
) -> tuple[float, NDArray[np.int64], NDArray[np.float64]]:
    """Time the sklearn loop over the first `subset` cells: (seconds, chosen K, WSS rows)."""
    chosen = np.zeros(subset, dtype=np.int64)
    wss = np.full((subset, args.max_k), np.nan)
    params = (args.max_k, args.n_init, args.max_iter, args.selection)
    rule = (args.wss_threshold, args.min_wss_drop)
    first = cells.velocity[cells.offsets[0] : cells.offsets[1]]
    _elbow_sklearn(first, int(cells.seeds[0]), *params, *rule)  # warm-up, untimed
    start = time.perf_counter()
    for c in range(subset):
        points = cells.velocity[cells.offsets[c] : cells.offsets[c + 1]]
        chosen[c], wss[c] = _elbow_sklearn(points, int(cells.seeds[c]), *params, *rule)
    return time.perf_counter() - start, chosen, wss


def run_crowdmap(
    cells: Cells, args: argparse.Namespace
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """One batched Rust call over all cells, stopping each cell at its elbow."""
    wss, _, _, _, chosen = _core.kmeans_cells(
        cells.velocity,
        cells.offsets,
        cells.seeds,
        args.max_k,
        n_init=args.n_init,
        max_iter=args.max_iter,
        selection=args.selection,
        wss_threshold=args.wss_threshold,
        min_wss_drop=args.min_wss_drop,
    )
    return chosen, wss


def run_mapper(
    obs: NDArray[np.float64], extent: tuple[float, float, float, float], args: argparse.Namespace
) -> NDArray[np.int64]:
    """The full CrowdMapper path; returns the number of modes per cell (row-major)."""
    flow_map = (
        CrowdMapper(
            resolution=args.resolution,
            extent=extent,
            max_clusters=args.max_k,
            selection=args.selection,
            wss_threshold=args.wss_threshold,
            min_wss_drop=args.min_wss_drop,
            n_init=args.n_init,
            max_iter=args.max_iter,
            dt=args.dt,
            seed=args.seed,
        )
        .fit(obs)
        .flow_map()
    )
    return np.count_nonzero(flow_map.mode_count > 0, axis=-1).ravel()


def timed(fn: Callable[[], T], repeat: int) -> tuple[float, T]:
    """Median wall time of `repeat` calls after one untimed warm-up; also the last result."""
    result = fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def histogram(k: NDArray[np.int64], max_k: int, label: str = "K") -> str:
    counts = np.bincount(k, minlength=max_k + 1)
    return "  ".join(f"{label}={j}: {counts[j]:5d}" for j in range(1, max_k + 1))


def _thread_report() -> str:
    pools: dict[str, set[int]] = {}
    for pool in threadpool_info():
        pools.setdefault(f"{pool['user_api']}/{pool['internal_api']}", set()).add(
            pool["num_threads"]
        )
    return ", ".join(f"{api}={'/'.join(map(str, sorted(n)))}" for api, n in sorted(pools.items()))


def _cpu_count() -> int:
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cells", type=int, default=2000, help="number of synthetic cells")
    p.add_argument("--seed", type=int, default=0, help="seed of the data generator")
    p.add_argument("--n-init", type=int, default=3, help="K-means restarts, both sides")
    p.add_argument("--max-iter", type=int, default=100, help="Lloyd iterations, both sides")
    p.add_argument("--max-k", type=int, default=4, help="largest K (CrowdMapper max_clusters)")
    p.add_argument("--selection", choices=("mean", "paper"), default="mean")
    p.add_argument("--wss-threshold", type=float, default=0.5)
    p.add_argument("--min-wss-drop", type=float, default=0.3)
    p.add_argument(
        "--sklearn-cells",
        type=int,
        default=None,
        help="run sklearn on the first this-many cells and extrapolate (default: all)",
    )
    p.add_argument(
        "--sklearn-threads",
        type=int,
        default=1,
        help="OpenMP/BLAS threads for sklearn (default 1: a cell has <= 100 points, "
        "one 256-sample chunk, so more threads only add overhead)",
    )
    p.add_argument("--repeat", type=int, default=5, help="timed runs of the crowdmap paths")
    p.add_argument("--resolution", type=float, default=1.0, help="cell side, m")
    p.add_argument("--dt", type=float, default=1.0, help="observation window, s")
    args = p.parse_args(argv)
    if args.cells < 1 or args.n_init < 1 or args.max_iter < 1 or args.max_k < 1 or args.repeat < 1:
        p.error("--cells, --n-init, --max-iter, --max-k and --repeat must be >= 1")
    if args.sklearn_cells is None:
        args.sklearn_cells = args.cells
    if not 1 <= args.sklearn_cells <= args.cells:
        p.error("--sklearn-cells must be in 1..--cells")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    cells = make_cells(args.cells, rng)
    obs = make_observations(cells, rng, args.resolution, args.dt)
    side = int(cells.cols.max()) + 1, int(cells.rows.max()) + 1
    extent = (0.0, 0.0, side[0] * args.resolution, side[1] * args.resolution)
    m = args.sklearn_cells
    n = cells.counts

    print("Per-cell K-means + elbow rule: scikit-learn loop vs crowdmap Rust core")
    print(
        f"cells: {cells.n_cells}   observations: {obs.shape[0]}   "
        f"points/cell: {n.min()}..{n.max()} (mean {n.mean():.1f})   "
        f"true flows/cell: {histogram(cells.n_flows, 3, 'flows')}"
    )
    print(
        f"K = 1..{args.max_k}, n_init={args.n_init}, max_iter={args.max_iter}, "
        f"selection={args.selection!r}, wss_threshold={args.wss_threshold}, "
        f"min_wss_drop={args.min_wss_drop}, data seed={args.seed}"
    )

    # crowdmap ------------------------------------------------------------------------
    cm_time, (cm_k, cm_wss) = timed(lambda: run_crowdmap(cells, args), args.repeat)
    map_time, map_modes = timed(lambda: run_mapper(obs, extent, args), args.repeat)
    grid_index = cells.rows * side[0] + cells.cols
    map_modes = map_modes[grid_index]

    # scikit-learn --------------------------------------------------------------------
    with threadpool_limits(limits=args.sklearn_threads):
        sk_threads = _thread_report()
        sk_time, sk_k, sk_wss_rows = run_sklearn(cells, m, args)
    sk_time_all = sk_time * cells.n_cells / m

    # The incremental loop must pick what select_k picks from the WSS it saw: fill the
    # K it never fitted (after the decision) with +inf, which select_k then never reads.
    filled = np.where(
        np.isnan(sk_wss_rows) & (np.arange(1, args.max_k + 1) <= n[:m, None]), np.inf, sk_wss_rows
    )
    rule_ok = np.array_equal(
        select_k(filled, n[:m], args.selection, args.wss_threshold, args.min_wss_drop), sk_k
    )
    sk_total = float(sk_wss_rows[np.arange(m), sk_k - 1].sum())
    cm_total = float(cm_wss[np.arange(m), cm_k[:m] - 1].sum())
    rel = abs(sk_total - cm_total) / cm_total
    fits = int(np.count_nonzero(~np.isnan(sk_wss_rows[:, 1:])))  # K = 1 needs no fit

    # report --------------------------------------------------------------------------
    rayon = os.environ.get("RAYON_NUM_THREADS")
    print()
    print(
        f"threads: scikit-learn via threadpoolctl limit {args.sklearn_threads} ({sk_threads}), "
        "one Python loop over cells;"
    )
    print(
        f"         crowdmap Rust core: rayon over "
        f"{rayon + ' (RAYON_NUM_THREADS)' if rayon else f'all {_cpu_count()} cores'}, "
        "cells in parallel"
    )
    print()
    sk_note = "" if m == cells.n_cells else f"; measured {sk_time:.3f} s on {m} cells"
    per_cell = 1e3 / cells.n_cells
    print(
        f"scikit-learn loop      : {sk_time_all:9.3f} s  {1e3 * sk_time / m:8.3f} ms/cell  "
        f"({fits} KMeans fits, stops at the elbow; one pass{sk_note})"
    )
    print(
        f"crowdmap kmeans_cells  : {cm_time:9.3f} s  {cm_time * per_cell:8.3f} ms/cell  "
        f"(elbow rule in the core, stops at it; median of {args.repeat})"
    )
    print(
        f"crowdmap full mapper   : {map_time:9.3f} s  {map_time * per_cell:8.3f} ms/cell  "
        f"(CrowdMapper(...).fit(obs).flow_map(); median of {args.repeat})"
    )
    print(f"speed-up (sklearn / crowdmap kmeans_cells)           : {sk_time_all / cm_time:8.1f}x")
    print(f"speed-up (sklearn / crowdmap full mapper)          : {sk_time_all / map_time:8.1f}x")
    print()
    scope = "all" if m == cells.n_cells else f"first {m}"
    print(f"total WSS of chosen K over {scope} cells, (m/s)^2:")
    print(f"  scikit-learn: {sk_total:.4f}")
    print(f"  crowdmap    : {cm_total:.4f}")
    ok = rel <= TOLERANCE and rule_ok
    print(
        f"  relative difference: {100 * rel:.4f} %  (tolerance {100 * TOLERANCE:.0f} %)  "
        f"{'PASS' if rel <= TOLERANCE else 'FAIL'}"
    )
    print(f"  sklearn loop's K == select_k on its WSS: {'yes' if rule_ok else 'NO (FAIL)'}")
    print()
    print(f"chosen K over {scope} cells:")
    print(f"  scikit-learn: {histogram(sk_k, args.max_k)}")
    print(f"  crowdmap    : {histogram(cm_k[:m], args.max_k)}")
    print(f"  cells with a different K: {int(np.count_nonzero(sk_k != cm_k[:m]))} of {m}")
    if m != cells.n_cells:
        print(f"  crowdmap, all {cells.n_cells} cells: {histogram(cm_k, args.max_k)}")
    print(
        f"  full mapper, modes per cell, all cells (own per-cell seeds and sample order): "
        f"{histogram(map_modes, args.max_k)}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
