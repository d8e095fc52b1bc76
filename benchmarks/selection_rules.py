"""Held-out flow matching of the mapper's rules on real recordings, beside two baseline maps.

Run from the repository root (data default to ../shared/data)::

    python benchmarks/selection_rules.py [DATA_ROOT]

Recordings: ETH/UCY hotel, zara01 and zara02 (a map is built from the observations starting
in the first 60 % of the recording and scored on those starting after it) and every ATC
hour with train and test tracks (built on the hour's train tracks, scored on its test
tracks; 1 m cells centred on integer coordinates, as CLiFF-maps are). Rows: every
`CrowdMapper` selection rule, the default rule with 8-direction modes, the default and the
``"q"`` rule with spatial smoothing (``borrow_neighbours``), the default rule with
exponential forgetting (``half_life``, `HALF_LIVES`, the map as of the last training
movement), and the baselines: all eight
directions in every mapped cell ("uninformed") and each cell's most frequent of eight
compass directions ("histogram"), also smoothed the same way. Observations slower than
the mapper's min_speed are excluded from building and scoring alike, for every row.
Printed per map: q, q̂, coverage (share of the held-out movements in cells with modes),
mean directions per matched movement, the held-out NLL (nats per (m/s rad)) and the NLL
under the map's Dirichlet-process predictive density (concentration ``DP_ALPHA`` = 1
movement, `crowdmap.flowmap.FlowMap.log_density`). Then, per
recording, the q of the ``mean`` and ``"q"`` rules minus the histogram's (plain against
plain, smoothed against smoothed) with a 95 % interval from a bootstrap that resamples the
cells the held-out movements fall in (movements in one cell share its map, so they are not
independent draws), and the three cells that favour the histogram most.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
from crowdmap import CrowdMapper, observations_from_tracks
from crowdmap.baseline_maps import histogram_map, uninformed_map
from crowdmap.datasets import read_tracks
from crowdmap.flowmap import FlowMap
from crowdmap.mapper import SELECTIONS, borrow_from_neighbours
from crowdmap.metrics import flow_match, held_out_score

ETH_UCY = ("hotel", "zara01", "zara02")
SPLIT = 0.6
DP_ALPHA = 1.0  # movements: the Dirichlet process's concentration, its customary unit value
BOOTSTRAP = 2000  # resamples of the cells
#: Forgetting half-lives, s (two and ten minutes; hotel's first 60 % lasts seven): does
#: weighing the newest movements more follow a flow that shifts within a recording?
HALF_LIVES = (120.0, 600.0)


def cell_bootstrap(
    diff: np.ndarray, cells: np.ndarray, rng: np.random.Generator
) -> tuple[float, float, float]:
    """Mean of `diff` (shape (N,), one value per movement) and the 2.5 and 97.5
    percentiles of its mean over `BOOTSTRAP` resamples, with replacement, of the distinct
    values of `cells` (shape (N,), each movement's cell), each taking all its movements."""
    keys, inverse = np.unique(cells, return_inverse=True)
    sums = np.bincount(inverse, weights=diff, minlength=keys.size)
    counts = np.bincount(inverse, minlength=keys.size)
    picks = rng.integers(0, keys.size, size=(BOOTSTRAP, keys.size))
    means = sums[picks].sum(axis=1) / counts[picks].sum(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(diff.mean()), float(low), float(high)


def against_histogram(
    name: str, maps: dict[str, FlowMap], test: np.ndarray, rng: np.random.Generator
) -> None:
    """Print each rule's q minus the histogram's, with its cell-bootstrap interval, and the
    cells where the histogram gains most (`test`: the scored movements, shape (N, 4))."""
    grid = maps["histogram (1 dir)"].grid
    rows, cols, inside = grid.cell_of(test[:, :2])
    cells = np.where(inside, rows * grid.shape[1] + cols, -1)  # off the map: one group
    for rule, baseline in (
        ("mean", "histogram (1 dir)"),
        ("q", "histogram (1 dir)"),
        ("mean, smoothed", "histogram, smoothed"),
        ("q, smoothed", "histogram, smoothed"),
    ):
        _, ours, _ = flow_match(maps[rule], test)
        _, theirs, _ = flow_match(maps[baseline], test)
        d, low, high = cell_bootstrap(ours - theirs, cells, rng)
        line = f"{name:10s} {rule + ' - ' + baseline:40s} {d:+.3f} [{low:+.3f}, {high:+.3f}]"
        if rule == "q":
            inverse = np.unique(cells, return_inverse=True)[1]
            loss = np.bincount(inverse, weights=theirs - ours) / test.shape[0]
            worst = np.argsort(-loss)[:3]
            line += "; histogram's largest gains: " + ", ".join(
                f"cell ({rows[inverse == w][0]}, {cols[inverse == w][0]}) {loss[w]:+.4f}"
                f" ({np.sum(inverse == w)} movements)"
                for w in worst
            )
        print(line)


Recording = tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]


def recordings(root: Path) -> list[Recording]:
    """(name, train observations, their window starts in s, test observations, the mapper's
    grid origin) each."""
    out = []
    for scene in ETH_UCY:
        tracks = read_tracks(root / "eth_ucy" / scene)
        split = tracks.t.min() + SPLIT * tracks.duration
        train, when = observations_from_tracks(tracks, until=split, return_time=True)
        test = observations_from_tracks(tracks, start=split)
        out.append((scene, train, when, test, (0.0, 0.0)))
    atc = root / "atc" / "tracks"
    hours = sorted(
        int(m.group(1))
        for f in atc.glob("atc-1024-*_train.csv")
        if (m := re.match(r"atc-1024-(\d+)_train", f.name))
        and (atc / f"atc-1024-{m.group(1)}_test.csv").is_file()
    )
    for h in hours:
        train_tracks = read_tracks(atc / f"atc-1024-{h}_train.csv", "atc")
        train, when = observations_from_tracks(train_tracks, return_time=True)
        test = observations_from_tracks(read_tracks(atc / f"atc-1024-{h}_test.csv", "atc"))
        out.append((f"ATC {h}:00", train, when, test, (-0.5, -0.5)))
    return out


def main(root: Path) -> None:
    """Print one table row per map and recording."""
    print(
        f"{'recording':10s} {'map':28s} {'q':>6s} {'q_hat':>6s} {'cover':>6s} "
        f"{'dirs':>5s} {'NLL':>6s} {'NLL DP':>6s}"
    )
    rng = np.random.default_rng(0)
    for name, train, when, test, origin in recordings(root):
        default = CrowdMapper(origin=origin)
        fast_train = train[train[:, 2] / default.dt >= default.min_speed]
        fast_test = test[test[:, 2] / default.dt >= default.min_speed]

        def build(
            train: np.ndarray = train,
            origin: tuple = origin,
            when: np.ndarray = when,
            **options: object,
        ) -> FlowMap:
            mapper = CrowdMapper(origin=origin, **options)  # type: ignore[arg-type]
            time = when if options.get("half_life") is not None else None
            return mapper.fit(train, time=time).flow_map()

        rows: list[tuple[str, FlowMap]] = [
            (selection, build(selection=selection)) for selection in SELECTIONS
        ]
        rows.append(("mean, 8 directions", build(directions="8")))
        rows.append(("mean, median direction", build(mode_direction="median")))
        rows.append(("mean, smoothed", build(borrow_neighbours=True)))
        rows.append(("q, smoothed", build(selection="q", borrow_neighbours=True)))
        for half_life in HALF_LIVES:
            rows.append((f"mean, half-life {half_life:g} s", build(half_life=half_life)))
        reference = rows[0][1]
        rows.append(("uninformed (8 dirs)", uninformed_map(reference)))
        histogram = histogram_map(fast_train, reference)
        rows.append(("histogram (1 dir)", histogram))
        rows.append(("histogram, smoothed", borrow_from_neighbours(histogram)))
        for label, flow_map in rows:
            s = held_out_score(flow_map, test, min_speed=default.min_speed, dt=default.dt)
            dp = held_out_score(
                flow_map, test, min_speed=default.min_speed, dt=default.dt, concentration=DP_ALPHA
            )
            nll = " ".join(f"{v:6.3f}" if np.isfinite(v) else "     -" for v in (s.nll, dp.nll))
            print(
                f"{name:10s} {label:28s} {s.q:6.3f} {s.q_hat:6.3f} {s.coverage:6.3f} "
                f"{s.mean_directions:5.2f} {nll}"
            )
        print(f"{name:10s} ({len(fast_train)} training, {s.n_observations} held-out observations)")
        against_histogram(name, dict(rows), fast_test, rng)


if __name__ == "__main__":
    here = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "data_root",
        nargs="?",
        type=Path,
        default=here.parent / "shared" / "data",
        help="folder holding eth_ucy/ and atc/ (default: ../shared/data)",
    )
    main(parser.parse_args().data_root)
