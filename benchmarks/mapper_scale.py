"""How CrowdMapper scales: ingest rate, small updates of a large map, a whole ATC day.

Run from the repository root (after ``pip install -e .``; ATC data default to
../shared/data/atc)::

    python benchmarks/mapper_scale.py [--atc-root ATC_ROOT]

On one core (the Rust core's thread pool is limited to one thread before crowdmap is
imported; numpy is single-threaded here), it times:

1. ingest: ``--movements`` random movements with uniform start positions over a
   ``--width`` x ``--height`` m map of ``--resolution`` m cells (`CrowdMapper` with that
   extent, defaults otherwise), fed with `partial_fit` in chunks of ``--chunk``:
   movements per second of the `partial_fit` calls alone, and of the calls plus the
   final `flow_map` (which clusters every cell). Two kinds of movements: "uniform"
   (directions uniform, speeds 0.3 to 2 m/s: no flow, so the elbow rule goes to many
   clusters, the clustering's worst case) and "lanes" (in 2 m bands, alternately east
   and west, direction noise 0.3 rad, speed 1.2 +- 0.2 m/s: one or two flows per cell);
2. update: on that map, `partial_fit` of ``--update`` more movements followed by
   `flow_map` (which copies the map) and by `flow_map(copy=False)` (which hands out
   read-only views it updates in place), median and range of ``--repeat`` runs each, ms;
3. ATC day: if the ATC tracks are there, the train tracks of every hour (read once,
   untimed), turned into 1 s movements with their times (`observations_from_tracks`) and
   fed hour by hour into one mapper (1 m cells centred on integer coordinates, as in
   ``benchmarks/atc_maps.py``), then `flow_map`, s; with and without forgetting.

Prints a table with each target (ingest >= 5,000,000 movements/s, update <= 5 ms,
ATC day < 1 s) and whether it was met.
"""

from __future__ import annotations

import os

os.environ.setdefault("RAYON_NUM_THREADS", "1")  # before crowdmap loads its Rust core

import argparse
import re
import statistics
import time
from pathlib import Path

import numpy as np
from crowdmap import CrowdMapper, observations_from_tracks
from crowdmap.datasets import read_tracks
from numpy.typing import NDArray

INGEST_TARGET = 5e6  # movements/s
UPDATE_TARGET = 5.0  # ms
ATC_TARGET = 1.0  # s


KINDS = ("uniform", "lanes")
LANE_WIDTH = 2.0  # m


def movements(
    n: int, width: float, height: float, kind: str, rng: np.random.Generator
) -> NDArray[np.float64]:
    """n movements [x, y, l, theta] (1 s window) starting uniformly on the map; `kind`
    is one of `KINDS` (see the module docstring)."""
    x, y = rng.uniform(0.0, width, n), rng.uniform(0.0, height, n)
    if kind == "uniform":
        return np.column_stack((x, y, rng.uniform(0.3, 2.0, n), rng.uniform(-np.pi, np.pi, n)))
    west = np.floor(y / LANE_WIDTH) % 2 == 1
    theta = np.where(west, np.pi, 0.0) + rng.normal(0.0, 0.3, n)
    speed = np.maximum(rng.normal(1.2, 0.2, n), 0.3)
    return np.column_stack((x, y, speed, theta))


def ingest(mapper: CrowdMapper, obs: NDArray[np.float64], chunk: int) -> tuple[float, float]:
    """Seconds of feeding `obs` in chunks, and of the final flow_map."""
    start = time.perf_counter()
    for i in range(0, obs.shape[0], chunk):
        mapper.partial_fit(obs[i : i + chunk])
    fed = time.perf_counter()
    mapper.flow_map()
    return fed - start, time.perf_counter() - fed


def updates(
    mapper: CrowdMapper,
    args: argparse.Namespace,
    kind: str,
    rng: np.random.Generator,
    copy: bool,
) -> list[float]:
    """ms of partial_fit(args.update movements) + flow_map(copy=copy), args.repeat times."""
    out = []
    for _ in range(args.repeat):
        obs = movements(args.update, args.width, args.height, kind, rng)
        start = time.perf_counter()
        mapper.partial_fit(obs).flow_map(copy=copy)
        out.append(1e3 * (time.perf_counter() - start))
    return out


def atc_day(root: Path, half_life: float | None) -> tuple[int, int, float] | None:
    """(hours, movements, seconds) of mapping every hour's train tracks, or None."""
    files = sorted(
        (int(m.group(1)), f)
        for f in (root / "tracks").glob("atc-1024-*_train.csv")
        if (m := re.match(r"atc-1024-(\d+)_train", f.name))
    )
    if not files:
        return None
    tracks = [(h, read_tracks(f, "atc")) for h, f in files]
    start = time.perf_counter()
    mapper = CrowdMapper(resolution=1.0, origin=(-0.5, -0.5), seed=0, half_life=half_life)
    n = 0
    for h, tr in tracks:
        obs, t = observations_from_tracks(tr, dt=1.0, return_time=True)
        mapper.partial_fit(obs, source=str(h), time=h * 3600.0 + t)
        n += obs.shape[0]
    mapper.flow_map()
    return len(tracks), n, time.perf_counter() - start


def verdict(ok: bool, by: str) -> str:
    return "met" if ok else f"MISSED ({by})"


def main() -> None:
    here = Path(__file__).resolve().parents[1]
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--movements", type=int, default=2_000_000)
    p.add_argument("--chunk", type=int, default=100_000)
    p.add_argument("--width", type=float, default=200.0, help="m")
    p.add_argument("--height", type=float, default=100.0, help="m")
    p.add_argument("--resolution", type=float, default=0.5, help="cell side, m")
    p.add_argument("--update", type=int, default=1000, help="movements per small update")
    p.add_argument("--repeat", type=int, default=20, help="small updates timed")
    p.add_argument("--atc-root", type=Path, default=here.parent / "shared/data/atc")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    extent = (0.0, 0.0, args.width, args.height)
    grid = CrowdMapper(resolution=args.resolution, extent=extent).grid
    assert grid is not None  # a mapper with an extent has its grid
    shape = grid.shape
    print(
        f"CrowdMapper on one core (RAYON_NUM_THREADS={os.environ['RAYON_NUM_THREADS']}); "
        f"{args.movements:,} movements over a {args.width:g} x {args.height:g} m map of "
        f"{args.resolution:g} m cells ({shape[0] * shape[1]:,} cells), chunks of {args.chunk:,}"
    )
    print()
    print(f"| {'measure':62s} | {'result':>24s} | {'target':>12s} | verdict |")
    print(f"|{'-' * 64}|{'-' * 26}|{'-' * 14}|---------|")
    for kind in KINDS:
        rng = np.random.default_rng(args.seed)
        obs = movements(args.movements, args.width, args.height, kind, rng)
        mapper = CrowdMapper(resolution=args.resolution, extent=extent)
        feed, first_map = ingest(mapper, obs, args.chunk)
        small = {copy: updates(mapper, args, kind, rng, copy) for copy in (True, False)}
        rate = args.movements / feed
        rate_map = args.movements / (feed + first_map)
        print(
            f"| {kind + ': ingest (partial_fit calls)':62s} | {rate:>18,.0f} mov/s "
            f"| {'>= 5,000,000':>12s} "
            f"| {verdict(rate >= INGEST_TARGET, f'{rate / INGEST_TARGET:.2f}x of it')} |"
        )
        print(
            f"| {kind + f': ingest + final flow_map ({first_map:.2f} s)':62s} | "
            f"{rate_map:>18,.0f} mov/s | {'':>12s} | |"
        )
        for copy, times in small.items():
            median = statistics.median(times)
            call = "flow_map()" if copy else "flow_map(copy=False)"
            label = f"{kind}: partial_fit({args.update:,}) + {call}, median of {args.repeat}"
            print(
                f"| {label:62s} | {median:>9.2f} ms ({min(times):.1f}-{max(times):.1f}) "
                f"| {'<= 5 ms':>12s} "
                f"| {verdict(median <= UPDATE_TARGET, f'{median / UPDATE_TARGET:.1f}x of it')} |"
            )
    for half_life in (None, 1800.0):
        day = atc_day(args.atc_root, half_life)
        label = "no forgetting" if half_life is None else f"half_life {half_life:g} s"
        if day is None:
            print(f"| {'ATC day: no tracks under ' + str(args.atc_root):62s} | | | |")
            break
        hours, n, sec = day
        print(
            f"| {f'ATC day, {hours} hours, {n:,} movements, {label}':62s} | "
            f"{sec:>22.3f} s | {'< 1 s':>12s} "
            f"| {verdict(sec < ATC_TARGET, f'{sec / ATC_TARGET:.1f}x of it')} |"
        )


if __name__ == "__main__":
    main()
