"""Held-out flow matching of the elbow rules on real recordings, beside two baseline maps.

Run from the repository root (recordings default to ../shared/data/eth_ucy)::

    python benchmarks/selection_rules.py [DATA_ROOT]

For each recording (hotel, zara01, zara02) a map is built from the observations starting in
the first 60 % of the recording and scored on those starting after it. Rows: every
`CrowdMapper` selection rule, with continuous and 8-direction modes, and the baselines:
all eight directions in every mapped cell ("uninformed") and each cell's most frequent of
eight compass directions ("histogram"). Observations slower than the mapper's min_speed
are excluded from building and scoring alike, for every row.
"""

from __future__ import annotations

import sys
from pathlib import Path

from crowdmap import CrowdMapper, observations_from_tracks
from crowdmap.baseline_maps import histogram_map, uninformed_map
from crowdmap.datasets import read_tracks
from crowdmap.mapper import SELECTIONS
from crowdmap.metrics import held_out_score

SCENES = ("hotel", "zara01", "zara02")
SPLIT = 0.6


def main(root: Path) -> None:
    """Print one table row per map and recording."""
    print(f"{'scene':8s} {'map':24s} {'q':>6s} {'q_hat':>6s} {'cover':>6s} {'dirs':>5s}")
    for scene in SCENES:
        tracks = read_tracks(root / scene)
        split = tracks.t.min() + SPLIT * tracks.duration
        train = observations_from_tracks(tracks, until=split)
        test = observations_from_tracks(tracks, start=split)
        default = CrowdMapper()
        fast_train = train[train[:, 2] / default.dt >= default.min_speed]

        def score(flow_map, test=test, m=default):
            return held_out_score(flow_map, test, min_speed=m.min_speed, dt=m.dt)

        rows = []
        for selection in SELECTIONS:
            for directions in ("continuous", "8"):
                mapper = CrowdMapper(selection=selection, directions=directions)
                flow_map = mapper.fit(train).flow_map()
                rows.append((f"{selection}/{directions}", score(flow_map)))
        reference = CrowdMapper().fit(train).flow_map()
        rows.append(("uninformed (8 dirs)", score(uninformed_map(reference))))
        histogram = histogram_map(fast_train, reference)
        rows.append(("histogram (1 dir)", score(histogram)))
        for name, s in rows:
            print(
                f"{scene:8s} {name:24s} {s.q:6.3f} {s.q_hat:6.3f} {s.coverage:6.3f} "
                f"{s.mean_directions:5.2f}"
            )
        print(
            f"{scene:8s} ({len(fast_train)} training, {rows[0][1].n_observations} held-out "
            "observations)"
        )


if __name__ == "__main__":
    here = Path(__file__).resolve().parents[1]
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else here.parent / "shared" / "data" / "eth_ucy")
