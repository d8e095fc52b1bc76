"""ATC tracks in, CLiFF-maps in and out, held-out NLL, and a grid that can match CLiFF's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _cli import crowdmap
from crowdmap import CrowdMapper, FlowMap, observations_from_tracks
from crowdmap.cliff import EIGEN_FLOOR, CliffMap, write_cliff
from crowdmap.datasets import read_tracks
from crowdmap.errors import InputError
from crowdmap.metrics import held_out_score

ATC = Path(__file__).resolve().parents[2] / "shared" / "data" / "atc"
needs_atc = pytest.mark.skipif(
    not (ATC / "tracks").is_dir(), reason=f"the ATC data are not at {ATC} (../shared absent)"
)


def _atc_rows(path: Path, rows: list[str]) -> Path:
    path.write_text("\n".join(rows) + "\n")
    return path


def test_atc_reader_reads_both_layouts_in_metres(tmp_path: Path) -> None:
    six = _atc_rows(
        tmp_path / "six.csv",
        ["100.0,7,1.0,2.0,1.0,0.0", "101.0,7,2.0,2.0,1.0,0.0", "100.5,8,0.0,0.0,0.5,1.5"],
    )
    eight = _atc_rows(
        tmp_path / "eight.csv",
        ["100.0,7,1000,2000,1700,1000,0,0", "101.0,7,2000,2000,1700,1000,0,0"],
    )
    a, b = read_tracks(six, "atc"), read_tracks(eight, "atc")
    assert np.allclose(b.xy, [[1.0, 2.0], [2.0, 2.0]])  # millimetres -> metres
    assert np.allclose(a.xy[a.id == 7], b.xy) and np.allclose(a.t[a.id == 7], [0.0, 1.0])
    assert a.t[a.id == 8][0] == pytest.approx(0.5)  # seconds since the first row
    assert a.clock == 100.0 and b.clock == 100.0  # the first row's Unix time


def _walkers(path: Path, start: float, vx: float) -> Path:
    """An ATC file of 20 walkers crossing x = 0..10 m at `vx` m/s, one every 5 s from the
    Unix time `start`, each sampled every second."""
    x0 = 0.0 if vx > 0 else 10.0
    rows = [
        f"{start + 5 * i + k:.3f},{i},{x0 + vx * k:.3f},{0.2 * i:.3f},{abs(vx)},0"
        for i in range(20)
        for k in range(12)
    ]
    return _atc_rows(path, rows)


def test_the_cli_forgets_along_the_recordings_clocks(tmp_path: Path) -> None:
    # the same corridor walked east, then an hour later west: both flows without
    # forgetting, the later one alone with a half-life far shorter than the hour
    east = _walkers(tmp_path / "east.csv", 1351040400.0, 0.9)
    west = _walkers(tmp_path / "west.csv", 1351044000.0, -0.9)
    for half_life, flows in ((None, {1, -1}), ("60", {-1})):
        out = tmp_path / f"m{half_life}.npz"
        extra = [] if half_life is None else ["--half-life", half_life]
        res = crowdmap("map", east, west, "--format", "atc", *extra, "--out", out)
        assert res.returncode == 0, res.stderr
        m = FlowMap.load(out)
        angles = m.mode_angle[~np.isnan(m.mode_angle)]
        assert set(np.sign(np.round(np.cos(angles)))) == flows
        assert m.meta["crowdmap_mapper"]["half_life"] == (None if half_life is None else 60.0)
    # given in the other order, the clocks still say which flow is the newer
    res = crowdmap("map", west, east, "--format", "atc", "--half-life", "60", "--out", out)
    angles = FlowMap.load(out).mode_angle
    assert res.returncode == 0 and np.all(np.cos(angles[~np.isnan(angles)]) < 0)


def test_the_cli_refuses_to_forget_across_recordings_without_clocks(tmp_path: Path) -> None:
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    for f in (a, b):  # obsmat: frame id x z y vx vz vy
        f.write_text("".join(f"{10 * k} 1 {0.4 * k} 0 1 0 0 0\n" for k in range(30)))
    res = crowdmap("map", a, b, "--half-life", "60", "--out", tmp_path / "m.npz")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        f"crowdmap: error: --half-life: {a} has no clock (its time counts from its own first "
        "frame), so several recordings cannot be put in order; give one recording, or ATC "
        "files or ROS bags"
    ]
    res = crowdmap("map", a, "--half-life", "60", "--out", tmp_path / "m.npz")
    assert res.returncode == 0, res.stderr
    res = crowdmap("map", a, "--half-life", "0", "--out", tmp_path / "m.npz")
    assert res.returncode == 2 and "--half-life: expected a time > 0 s" in res.stderr


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (["100,7,1,2,1,0", "101,7,2,2"], r"bad\.csv:2: expected 6 columns"),
        (["100,7,1,2,1,0,0"], r"bad\.csv:1: expected 6 or 8 columns"),
        (["100,7,1,nan,1,0"], r"bad\.csv:1: expected finite numbers"),
        (
            ["101,7,1,2,1,0", "100,7,2,2,1,0"],
            r"bad\.csv:2: time goes backwards .* \(frame 100\.0 after 101\.0 on line 1\)",
        ),
        (["100,7,1,2,1,0", "100,7,1,2,1,0"], r"bad\.csv:2: time goes backwards or repeats"),
    ],
)
def test_atc_reader_names_the_line(tmp_path: Path, rows: list[str], message: str) -> None:
    with pytest.raises(InputError, match=message):
        read_tracks(_atc_rows(tmp_path / "bad.csv", rows), "atc")
    with pytest.raises(InputError, match="drop the frame rate"):
        read_tracks(_atc_rows(tmp_path / "ok.csv", ["1,1,0,0,1,0"]), "atc", frame_rate=2.0)


def _cliff(tmp_path: Path, rows: list[str]) -> Path:
    path = tmp_path / "map.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_cliff_density_integrates_to_one_and_wraps(tmp_path: Path) -> None:
    path = _cliff(
        tmp_path,
        [
            "0,0,1.0,3.0,0.04,0.01,0.01,0.3,0.7,10",  # a wide one near +pi: wraps
            "0,0,0.5,-1.0,0.02,0.0,0.0,0.05,0.3,10",
            "1,0,1.2,0.0,0.05,0.0,0.0,0.1,1.0,5",
        ],
    )
    m = CliffMap.read(path)
    speed = np.linspace(0.0, 4.0, 401)
    angle = np.linspace(-np.pi, np.pi, 400, endpoint=False)
    s, a = (g.ravel() for g in np.meshgrid(speed, angle))
    for centre in ((0.0, 0.0), (1.2, -0.3)):  # (1.2, -0.3) is in the cell of (1, 0)
        xy = np.repeat([centre], s.size, axis=0)
        total = (
            np.exp(m.log_density(xy, s, a)).sum() * (speed[1] - speed[0]) * (angle[1] - angle[0])
        )
        assert total == pytest.approx(1.0, abs=2e-3)
        dp = np.exp(m.log_density(xy, s, a, concentration=3.0)).sum()
        assert dp * (speed[1] - speed[0]) * (angle[1] - angle[0]) == pytest.approx(1.0, abs=2e-3)
    # the same direction in another 2 pi range has the same density
    one = m.log_density([[0.0, 0.0]], [1.0], [3.0])
    assert m.log_density([[0.0, 0.0]], [1.0], [3.0 - 2 * np.pi]) == pytest.approx(one)
    # one component alone: a normal density, by hand (the +-2 pi terms are negligible)
    ds, da = 0.1, 0.2
    expect = -np.log(2 * np.pi) - 0.5 * np.log(0.05 * 0.1) - 0.5 * (ds**2 / 0.05 + da**2 / 0.1)
    assert m.log_density([[1.0, 0.0]], [1.3], [0.2]) == pytest.approx(expect, abs=1e-6)
    assert m.mapped([[0.2, 0.1], [5.0, 5.0]]).tolist() == [True, False]
    off = m.log_density([[5.0, 5.0]], [1.0], [0.0])  # fallback: finite, direction uniform
    assert np.isfinite(off) and off == pytest.approx(m.log_density([[5.0, 5.0]], [1.0], [2.0]))


def test_cliff_reader_repairs_rounding_and_refuses_nonsense(tmp_path: Path) -> None:
    m = CliffMap.read(
        _cliff(
            tmp_path,
            [
                "0,0,1.0,0.0,0.01464,0.02027,0.02027,0.02806,0.6,5",  # det < 0 by rounding
                "1,0,1.0,0.0,0,0,0,0,0.5,5",  # all zero
            ],
        )
    )
    assert m.n_repaired == 2 and m.n_renormalised == 2  # 0.6 and 0.5: both rescaled
    assert np.all(np.linalg.eigvalsh(m.covariance) >= EIGEN_FLOOR * (1 - 1e-9))
    assert m.weight.tolist() == [1.0, 1.0]
    for rows, message in (
        (["0,0,1,0,0.1,0.01,0.02,0.1,1,5"], r"map\.csv:1: expected a symmetric covariance"),
        (["0,0,1,0,-0.1,0,0,0.1,1,5"], r"map\.csv:1: expected a symmetric covariance"),
        (["0,0,1,0,0.1,0,0,0.1,-1,5"], r"map\.csv:1: expected a weight >= 0"),
        (["0,0,-3,0,0.1,0,0,0.1,1,5"], r"map\.csv:1: expected a mean speed >= 0 m/s"),
        (["0,0,1,0,0.1,0,0,0.1,1"], r"map\.csv:1: expected 10 columns"),
    ):
        with pytest.raises(InputError, match=message):
            CliffMap.read(_cliff(tmp_path, rows))
    far = CliffMap.read(_cliff(tmp_path, ["0,0,1,0,0.1,0,0,0.1,1,5", "1e12,0,1,0,0.1,0,0,0.1,1,5"]))
    with pytest.raises(InputError, match=r"CLiFF-map: its centres span 1e\+12 x 1 m"):
        far.to_flow_map()  # not a 1.4 PB allocation


def test_a_crowdmap_map_written_as_cliff_reads_back_with_its_modes(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    east = np.column_stack(
        (rng.uniform(0, 3, (300, 2)), rng.normal(1.2, 0.1, 300), rng.normal(0, 0.2, 300))
    )
    fm = CrowdMapper(origin=(-0.5, -0.5), seed=0).partial_fit(east).flow_map()
    back = CliffMap.read(write_cliff(fm, tmp_path / "out.csv"))
    assert np.allclose(back.center % 1.0, 0.0)  # centred on integers, CLiFF's grid
    assert np.all(np.abs(back.mean[:, 1]) < 0.2) and np.allclose(back.mean[:, 0], 1.2, atol=0.1)
    assert not (tmp_path / "out.csv.part").exists()
    with pytest.raises(InputError, match=r"is a folder"):
        write_cliff(fm, tmp_path)
    # both densities agree on where the mass is: east scores far above west
    xy = np.array([[1.0, 1.0], [1.0, 1.0]])
    for dens in (
        back.log_density(xy, [1.2, 1.2], [0.0, np.pi]),
        fm.log_density(xy, [1.2, 1.2], [0.0, np.pi]),
    ):
        assert dens[0] > dens[1] + 5


def test_held_out_nll_and_the_grid_origin() -> None:
    rng = np.random.default_rng(0)
    obs = np.column_stack(
        (rng.uniform(-3, 3, (500, 2)), rng.normal(1.0, 0.1, 500), rng.normal(0, 0.1, 500))
    )
    fm = CrowdMapper(origin=(-0.5, -0.5), seed=0).partial_fit(obs).flow_map()
    assert fm.grid.origin == (-3.5, -3.5)  # lines through half-integers
    assert fm.meta["crowdmap_mapper"]["origin"] == [0.5, 0.5]
    good = held_out_score(fm, obs)
    flipped = obs.copy()
    flipped[:, 3] += np.pi
    bad = held_out_score(fm, flipped)
    assert good.nll < bad.nll - 3 and good.nll == pytest.approx(good.nll_mapped, abs=0.5)
    with pytest.raises(InputError, match="origin: give either an extent or an origin"):
        CrowdMapper(extent=(0, 0, 5, 5), origin=(0.5, 0.5))


def test_a_map_without_modes_to_write_as_cliff_leaves_no_output(tmp_path: Path) -> None:
    """With --cliff, the map's other outputs are not written when the CLiFF-map cannot
    be (every movement slower than --min-speed leaves no mode)."""
    out = tmp_path / "out"
    res = crowdmap(
        "map", "--min-speed", "50", "--out", out / "m.npz", "--cliff", out / "m.csv",
        "--plot", out / "m.png",
    )  # fmt: skip
    assert res.returncode == 2 and "no cell has a mode with a speed" in res.stderr
    assert not out.exists()


def test_the_cli_writes_a_cliff_map_and_scores_one_with_its_own_density(
    tmp_path: Path,
) -> None:
    # two walkers a second apart east along y = 0.5 and y = 1.5, 1.2 m/s, 40 s each
    t = np.arange(40.0)
    rows = [
        f"{ti},{pid},{1.2 * ti % 6:.3f},{y},1.2,0.0" for pid, y in ((1, 0.5), (2, 1.5)) for ti in t
    ]
    data = _atc_rows(tmp_path / "east.csv", rows)
    npz, csv = tmp_path / "m.npz", tmp_path / "sub" / "m.csv"
    res = crowdmap(
        "map", data, "--format", "atc", "--origin=-0.5,-0.5", "--out", npz, "--cliff", csv
    )
    assert res.returncode == 0, res.stderr
    assert f"{csv}: CLiFF-map CSV" in res.stdout
    cliff = CliffMap.read(csv)
    both = [
        json.loads(crowdmap("evaluate-map", m, data, "--format", "atc", "--json").stdout)
        for m in (npz, csv)
    ]
    obs = observations_from_tracks(read_tracks(data, "atc"), dt=1.0)
    own = held_out_score(cliff.to_flow_map(), obs, density=cliff)
    assert both[1]["nll"] == pytest.approx(own.nll, rel=1e-12)
    # the CSV is scored with the semi-wrapped normals, not with the map's von Mises modes
    native = held_out_score(FlowMap.load(npz), obs, min_speed=0.2)
    assert both[0]["nll"] == pytest.approx(native.nll, rel=1e-12)
    assert both[1]["nll"] != pytest.approx(both[0]["nll"], rel=1e-6)
    assert both[1]["q"] == pytest.approx(both[0]["q"]) and both[1]["repaired_covariances"] == 0
    for m, dens in ((npz, None), (csv, cliff)):
        res = crowdmap("evaluate-map", m, data, "--format", "atc", "--concentration", "2", "--json")
        fm = FlowMap.load(npz) if dens is None else cliff.to_flow_map()
        speed_floor = 0.2 if dens is None else 0.0
        dp = held_out_score(fm, obs, min_speed=speed_floor, density=dens, concentration=2.0)
        assert json.loads(res.stdout)["nll"] == pytest.approx(dp.nll, rel=1e-12)
    # a CLiFF-map read at the wrong cell size is refused, naming the line
    off = _cliff(tmp_path, ["0,0,1,0,0.1,0,0,0.1,1,5", "1,0.5,1,0,0.1,0,0,0.1,1,5"])
    res = crowdmap("evaluate-map", off, data, "--format", "atc")
    assert (
        res.returncode == 2 and "map.csv:2: cell centre (1, 0.5) is not on the grid" in res.stderr
    )
    assert "Traceback" not in res.stderr
    res = crowdmap("evaluate-map", off, data, "--format", "atc", "--cliff-resolution", "0.5")
    assert res.returncode == 0, res.stderr
    res = crowdmap("evaluate-map", off, data, "--format", "atc", "--cliff-resolution", "0")
    assert res.returncode == 2 and "--cliff-resolution: expected a cell side > 0 m" in res.stderr
    res = crowdmap("evaluate-map", npz, data, "--format", "atc", "--cliff-resolution", "1")
    assert res.returncode == 2 and "--cliff-resolution: applies to a CLiFF-map" in res.stderr


@pytest.mark.slow
@needs_atc
def test_map_and_evaluate_an_atc_hour_on_cliffs_grid(tmp_path: Path) -> None:
    out = tmp_path / "atc.npz"
    train, test = ATC / "tracks/atc-1024-10_train.csv", ATC / "tracks/atc-1024-10_test.csv"
    res = crowdmap("map", train, "--format", "atc", "--origin=-0.5,-0.5", "--out", out)
    assert res.returncode == 0, res.stderr
    res = crowdmap("evaluate-map", out, test, "--format", "atc", "--json")
    assert res.returncode == 0, res.stderr
    score = json.loads(res.stdout)
    assert score["coverage"] > 0.9 and 0 < score["nll"] < 5 and score["q"] > 0.5
    cliff = CliffMap.read(ATC / "cliff_online/atc_1024_10_11.csv")
    assert np.allclose(cliff.center % 1.0, 0.0)
    res = crowdmap(
        "evaluate-map",
        ATC / "cliff_online/atc_1024_10_11.csv",
        test,
        "--format",
        "atc",
        "--min-speed",
        "0.2",
        "--json",
    )
    assert res.returncode == 0, res.stderr
    theirs = json.loads(res.stdout)
    assert theirs["coverage"] > 0.99 and theirs["n_observations"] == score["n_observations"]
    assert theirs["repaired_covariances"] == cliff.n_repaired > 0
    assert np.isfinite(theirs["nll"]) and theirs["nll"] > score["nll"]
    res = crowdmap("map", train, "--format", "atc", "--origin", "1,nan", "--out", out)
    assert res.returncode == 2 and "--origin: expected finite X,Y" in res.stderr


def test_evaluate_map_warns_when_the_map_misses_the_data(tmp_path: Path) -> None:
    rows = [f"{t},1,{100 + t},0,1,0" for t in range(10)]
    data = _atc_rows(tmp_path / "far.csv", rows)
    rng = np.random.default_rng(1)
    near = np.column_stack((rng.uniform(0, 3, (100, 2)), np.ones(100), np.zeros(100)))
    CrowdMapper(seed=0).partial_fit(near).flow_map().save(tmp_path / "m.npz")
    res = crowdmap("evaluate-map", tmp_path / "m.npz", data, "--format", "atc", "--json")
    assert res.returncode == 0 and "none of the 9 movements start in a mapped cell" in res.stderr
    assert json.loads(res.stdout)["nll_mapped"] is None  # strict JSON: no NaN
    # a third of the data on the map is still most of it off: warned too
    near_track = [f"{t},2,{0.2 + 0.5 * t},1,0.5,0" for t in range(6)]
    some = _atc_rows(tmp_path / "some.csv", rows + near_track)
    res = crowdmap("evaluate-map", tmp_path / "m.npz", some, "--format", "atc")
    assert res.returncode == 0 and "only 35.7 % of the 14 movements start in" in res.stderr


def test_evaluate_map_warns_of_movements_no_pedestrian_makes(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    near = np.column_stack((rng.uniform(0, 3, (100, 2)), np.ones(100), np.zeros(100)))
    CrowdMapper(seed=0).partial_fit(near).flow_map().save(tmp_path / "m.npz")
    atc = ("--format", "atc")
    walk = [f"{t},1,{0.2 + 0.25 * t},1,1,0" for t in range(12)]
    res = crowdmap("evaluate-map", tmp_path / "m.npz", _atc_rows(tmp_path / "w.csv", walk), *atc)
    assert res.returncode == 0 and "faster than" not in res.stderr
    # the same walker, with one position 40 m off (a tracking error): two 40 m/s movements
    jump = [*walk[:2], "2,1,41.2,1,1,0", *walk[3:]]
    res = crowdmap("evaluate-map", tmp_path / "m.npz", _atc_rows(tmp_path / "j.csv", jump), *atc)
    assert res.returncode == 0
    assert "2 movements are faster than 12 m/s (the fastest 40.8 m/s)" in res.stderr


def test_a_map_on_crowdmaps_own_grid_round_trips_cell_by_cell(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 4, (400, 2))  # east in x < 2, west beyond: cells 0.5 m off integers
    angle = np.where(xy[:, 0] < 2, 0.0, np.pi) + rng.normal(0, 0.1, 400)
    fm = CrowdMapper(seed=0).fit(np.column_stack((xy, np.full(400, 1.2), angle))).flow_map()
    back = CliffMap.read(write_cliff(fm, tmp_path / "m.csv"))
    assert back.n_renormalised == 0  # no two cells merged
    east, west = (back.log_density([[x, 0.5]] * 2, [1.2, 1.2], [0.0, np.pi]) for x in (1.5, 2.5))
    assert east[0] > east[1] + 5 and west[1] > west[0] + 5
    grid = back.to_flow_map().grid
    assert grid.origin == fm.grid.origin and grid.shape == fm.grid.shape
