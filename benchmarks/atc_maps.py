"""crowdmap's flow map against the published online CLiFF-map on the ATC shopping centre.

Run from the repository root (data default to ../shared/data/atc)::

    python benchmarks/atc_maps.py [ATC_ROOT] [--out atc_maps]

For each hour H with train and test tracks, crowdmap maps (1 m cells centred on integer
coordinates, CLiFF's grid) from the train tracks of hour H alone and of every available
hour up to H, and every map, with the online CLiFF-map published after hour H (which has
seen hours 9..H), scores the same held-out movements: the 1 s displacements of hour H's
test tracks (x, y at the start; speed = distance / 1 s; direction). The maps fed every
hour so far are also built with exponential forgetting (``--half-lives``, default 30 and
60 minutes; each file's time is taken from the start of its hour), and as a time-of-day
map (`crowdmap.periodic.PeriodicMapper`, 1 h bins) asked for hour H. Movements slower
than 0.2 m/s are left out as crowdmap's mapper leaves them out (its density is that of
moving people); the NLL of every movement, slow ones included, is printed too. Printed
per map: mean NLL of the moving movements (nats per (m/s rad); outside a map's cells its
fallback density), the same over the movements in cells that both the hour's crowdmap
map and CLiFF's map cover, the median, the mean over all movements, the mean under each
map's Dirichlet-process predictive density (concentration ``DP_ALPHA`` = 1 movement: a
cell of n movements gives 1 / (n + 1) of its density to the fallback; CLiFF's n is its
motion_ratio), the share of movements in the map's cells, and the paper's q̂ and q
(CLiFF's components as directions). Writes ``result.json``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
from crowdmap import CrowdMapper, observations_from_tracks
from crowdmap.cliff import CliffMap
from crowdmap.datasets import read_tracks
from crowdmap.flowmap import FlowMap
from crowdmap.metrics import held_out_score
from crowdmap.periodic import PeriodicMapper

MIN_SPEED = 0.2  # m/s, the mapper's default
DP_ALPHA = 1.0  # movements: the Dirichlet process's concentration, its customary unit value


def _scores(
    density: np.ndarray,
    density_all: np.ndarray,
    density_dp: np.ndarray,
    mapped: np.ndarray,
    both: np.ndarray,
    flow_map: FlowMap,
    obs: np.ndarray,
) -> dict[str, float]:
    nll = -density
    held = held_out_score(flow_map, obs, min_speed=MIN_SPEED)
    return {
        "nll": float(nll.mean()),
        "nll_both": float(nll[both].mean()),
        "nll_median": float(np.median(nll)),
        "nll_all_speeds": float(-density_all.mean()),
        "nll_dp": float(-density_dp.mean()),
        "in_map": float(mapped.mean()),
        "q_hat": held.q_hat,
        "q": held.q,
    }


def main() -> None:
    """Map, score, print, write result.json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    parser.add_argument("root", nargs="?", type=Path, default=here.parent / "shared/data/atc")
    parser.add_argument("--out", type=Path, default=Path("atc_maps"))
    parser.add_argument(
        "--half-lives",
        type=lambda text: [float(v) for v in text.split(",")],
        default=[1800.0, 3600.0],
        help="comma-separated forgetting half-lives, s, for the maps fed every hour so far",
    )
    args = parser.parse_args()
    hours = sorted(
        int(m.group(1))
        for f in (args.root / "tracks").glob("atc-1024-*_test.csv")
        if (m := re.match(r"atc-1024-(\d+)_test", f.name))
        and (args.root / "tracks" / f"atc-1024-{m.group(1)}_train.csv").is_file()
    )
    if not hours:
        raise SystemExit(f"{args.root}: no tracks/atc-1024-H_train.csv with its _test.csv")
    train = {h: read_tracks(args.root / f"tracks/atc-1024-{h}_train.csv", "atc") for h in hours}
    results: dict[str, dict[str, dict[str, float]]] = {}
    print(
        f"{'hour':>4s} {'map':44s} {'NLL':>7s} {'NLL both':>9s} {'median':>7s} "
        f"{'NLL all':>8s} {'NLL DP':>7s} {'in map':>7s} {'q_hat':>6s} {'q':>6s}"
    )
    for h in hours:
        test = read_tracks(args.root / f"tracks/atc-1024-{h}_test.csv", "atc")
        every = observations_from_tracks(test, dt=1.0)
        obs = every[every[:, 2] >= MIN_SPEED]
        feeds: dict[str, tuple[list[int], float | None]] = {f"crowdmap, hour {h}": ([h], None)}
        earlier = [g for g in hours if g <= h]
        if len(earlier) > 1:
            feeds[f"crowdmap, hours {earlier[0]}-{h}"] = (earlier, None)
            for half in args.half_lives:
                feeds[f"crowdmap, {earlier[0]}-{h}, half-life {half / 60:g} min"] = (earlier, half)
        maps: dict[str, FlowMap] = {}
        for name, (fed, half_life) in feeds.items():
            mapper = CrowdMapper(resolution=1.0, origin=(-0.5, -0.5), seed=0, half_life=half_life)
            for g in fed:
                obs_g, t_g = observations_from_tracks(train[g], dt=1.0, return_time=True)
                # each file's time starts at its first row, just after the hour began
                mapper.partial_fit(obs_g, source=str(g), time=g * 3600.0 + t_g)
            maps[name] = mapper.flow_map()
        if len(earlier) > 1:
            # a time-of-day map (1 h bins) fed every hour so far, asked for hour H: with
            # one day of data its bin holds hour H alone
            periodic = PeriodicMapper(resolution=1.0, origin=(-0.5, -0.5), seed=0)
            for g in earlier:
                obs_g, t_g = observations_from_tracks(train[g], dt=1.0, return_time=True)
                periodic.partial_fit(obs_g, source=str(g), time=g * 3600.0 + t_g)
            maps[f"crowdmap, time of day, {earlier[0]}-{h}"] = periodic.flow_map(
                h * 3600.0 + 1800.0
            )
        cliff_path = args.root / f"cliff_online/atc_1024_{h}_{h + 1}.csv"
        cliff = CliffMap.read(cliff_path) if cliff_path.is_file() else None
        xy, speed, angle = obs[:, :2], obs[:, 2], obs[:, 3]
        covered = {}
        for name, fm in maps.items():
            r, c, inside = fm.grid.cell_of(xy)
            covered[name] = inside & (fm.n_modes[r, c] > 0)
        # the common subset: movements in cells of the hour-H map and of CLiFF's
        both = covered[f"crowdmap, hour {h}"].copy()
        if cliff is not None:
            both &= cliff.mapped(xy)
        results[str(h)] = {}
        all_args = (every[:, :2], every[:, 2], every[:, 3])
        rows = [
            (
                name,
                _scores(
                    fm.log_density(xy, speed, angle),
                    fm.log_density(*all_args),
                    fm.log_density(xy, speed, angle, DP_ALPHA),
                    covered[name],
                    both,
                    fm,
                    obs,
                ),
            )
            for name, fm in maps.items()
        ]
        if cliff is not None:
            dens = cliff.log_density(xy, speed, angle)
            dens_all = cliff.log_density(*all_args)
            dens_dp = cliff.log_density(xy, speed, angle, DP_ALPHA)
            cliff_fm = cliff.to_flow_map()
            score = _scores(dens, dens_all, dens_dp, cliff.mapped(xy), both, cliff_fm, obs)
            score["repaired_covariances"] = cliff.n_repaired
            score["renormalised_cells"] = cliff.n_renormalised
            rows.append((f"online CLiFF-map, hours 9-{h}", score))
        for name, s in rows:
            results[str(h)][name] = s
            print(
                f"{h:4d} {name:44s} {s['nll']:7.3f} {s['nll_both']:9.3f} {s['nll_median']:7.3f} "
                f"{s['nll_all_speeds']:8.3f} {s['nll_dp']:7.3f} {s['in_map']:7.3f} "
                f"{s['q_hat']:6.3f} {s['q']:6.3f}",
                flush=True,
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "result.json").write_text(json.dumps(results, indent=1))
    print(f"{args.out / 'result.json'}")


if __name__ == "__main__":
    main()
