"""FlowMap: the npz file format (version 2), loading errors and the ROS export."""

from __future__ import annotations

import json
import os
import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from _maps import MAP_LAYERS
from crowdmap import CrowdMapper, FlowMap, Grid, InputError, observations_from_tracks
from crowdmap.datasets.synthetic import two_lane_corridor
from crowdmap.flowmap import FORMAT_VERSION
from hypothesis import given, settings
from hypothesis import strategies as st

DOCUMENTED = {
    # name: (shape given rows, cols, K; dtype kind)
    "format_version": (lambda r, c, k: (), "i"),
    "origin": (lambda r, c, k: (2,), "f"),
    "resolution": (lambda r, c, k: (), "f"),
    "shape": (lambda r, c, k: (2,), "i"),
    "mode_angle": (lambda r, c, k: (r, c, k), "f"),
    "mode_speed": (lambda r, c, k: (r, c, k), "f"),
    "mode_weight": (lambda r, c, k: (r, c, k), "f"),
    "mode_count": (lambda r, c, k: (r, c, k), "i"),
    "cell_count": (lambda r, c, k: (r, c), "i"),
    "mode_kappa": (lambda r, c, k: (r, c, k), "f"),
    "mode_speed_std": (lambda r, c, k: (r, c, k), "f"),
    "coverage": (lambda r, c, k: (r, c), "f"),
    "meta": (lambda r, c, k: (), "U"),
}


def make_map(
    rows: int = 3,
    cols: int = 4,
    k: int = 3,
    seed: int = 0,
    origin: tuple[float, float] = (-1.5, 2.25),
    resolution: float = 0.5,
    meta: dict | None = None,
) -> FlowMap:
    """A consistent random map: modes sorted by weight, absent slots NaN / 0."""
    rng = np.random.default_rng(seed)
    n = rng.integers(0, k + 1, (rows, cols))
    present = np.arange(k) < n[..., None]
    counts = np.where(present, rng.integers(1, 50, (rows, cols, k)), 0)
    counts = -np.sort(-counts, axis=2)
    total = counts.sum(axis=2, keepdims=True)
    weight = np.where(present, counts / np.maximum(total, 1), np.nan)
    angle = np.where(present, rng.uniform(-np.pi, np.pi, (rows, cols, k)), np.nan)
    angle[0, 0, 0] = np.pi  # the closed end of (-pi, pi]
    present[0, 0, 0] = True
    counts[0, 0, 0] = max(counts[0, 0, 0], 1)
    weight[0, 0, 0] = 1.0 if n[0, 0] <= 1 else weight[0, 0, 0]
    speed = np.where(present, rng.uniform(0.2, 2.0, (rows, cols, k)), np.nan)
    cell_count = counts.sum(axis=2) + rng.integers(0, 3, (rows, cols))
    if meta is None:
        meta = {"crowdmap_mapper": {"resolution": resolution, "seed": seed}, "sources": ["a", "b"]}
    return FlowMap(
        Grid(origin, resolution, (rows, cols)), angle, speed, weight, counts, cell_count, meta
    )


def assert_maps_equal(a: FlowMap, b: FlowMap) -> None:
    assert a.grid == b.grid
    for name in MAP_LAYERS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)  # NaN == NaN here
        np.testing.assert_array_equal(np.isnan(x.astype(float)), np.isnan(y.astype(float)))
    assert a.meta == b.meta


def saved_arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {name: npz[name] for name in npz.files}


# ---------------------------------------------------------------- round trip


def test_save_load_round_trip_is_exact(tmp_path: Path):
    fm = make_map()
    assert np.isnan(fm.mode_angle).any() and (~np.isnan(fm.mode_angle)).any()
    path = fm.save(tmp_path / "map.npz")
    assert path == tmp_path / "map.npz"
    loaded = FlowMap.load(path)
    assert_maps_equal(fm, loaded)
    assert loaded.max_modes == fm.max_modes
    np.testing.assert_array_equal(loaded.n_modes, fm.n_modes)


def test_file_holds_exactly_the_documented_arrays(tmp_path: Path):
    rows, cols, k = 3, 4, 3
    fm = make_map(rows, cols, k)
    arrays = saved_arrays(fm.save(tmp_path / "map.npz"))  # plain numpy, no pickle

    assert set(arrays) == set(DOCUMENTED)
    for name, (shape, kind) in DOCUMENTED.items():
        assert arrays[name].shape == shape(rows, cols, k), name
        assert arrays[name].dtype.kind == kind, name
        if kind in "if":
            assert arrays[name].dtype.itemsize == 8, name
    assert int(arrays["format_version"]) == FORMAT_VERSION == 2
    np.testing.assert_array_equal(arrays["origin"], fm.grid.origin)
    assert float(arrays["resolution"]) == fm.grid.resolution
    np.testing.assert_array_equal(arrays["shape"], [rows, cols])
    np.testing.assert_array_equal(arrays["mode_angle"], fm.mode_angle)
    np.testing.assert_array_equal(arrays["mode_count"], fm.mode_count)
    assert json.loads(str(arrays["meta"])) == fm.meta
    # It is an ordinary zip of .npy members.
    with zipfile.ZipFile(tmp_path / "map.npz") as zf:
        assert sorted(zf.namelist()) == sorted(f"{name}.npy" for name in DOCUMENTED)


def test_npz_suffix_appended_when_missing(tmp_path: Path):
    fm = make_map()
    assert fm.save(tmp_path / "map") == tmp_path / "map.npz"
    assert fm.save(tmp_path / "map.v1") == tmp_path / "map.v1.npz"
    assert fm.save(str(tmp_path / "other.npz")) == tmp_path / "other.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.npz", "map.v1.npz", "other.npz"]
    assert_maps_equal(fm, FlowMap.load(tmp_path / "map.v1.npz"))


def test_save_creates_parent_folders(tmp_path: Path):
    path = make_map().save(tmp_path / "a" / "b" / "map.npz")
    assert path.is_file()


def test_load_reads_the_file_save_wrote_for_a_name_and_names_a_folder(tmp_path: Path):
    fm = make_map()
    assert fm.save(tmp_path / "zara01") == tmp_path / "zara01.npz"
    back = FlowMap.load(tmp_path / "zara01")
    np.testing.assert_array_equal(back.mode_angle, fm.mode_angle)
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError, match=r"folder: is a folder \(expected a crowdmap flow map"):
        FlowMap.load(tmp_path / "folder")
    with pytest.raises(InputError, match=r"none: no such file"):
        FlowMap.load(tmp_path / "none")


def test_functions_taking_a_map_name_a_path_given_instead(tmp_path: Path):
    from crowdmap.localization.flow_model import FlowMatchingModel
    from crowdmap.metrics import held_out_score
    from crowdmap.planning import Costmap
    from crowdmap.plotting import plot_flow_map

    path = str(make_map().save(tmp_path / "m.npz"))
    calls = [
        lambda: held_out_score(path, np.zeros((1, 4))),  # type: ignore[arg-type]
        lambda: FlowMatchingModel(path),  # type: ignore[arg-type]
        lambda: Costmap.build(Grid((0, 0), 1, (2, 2)), flow_map=path),  # type: ignore[arg-type]
        lambda: plot_flow_map(path),  # type: ignore[arg-type]
    ]
    for call in calls:
        with pytest.raises(InputError, match=r"^flow_map: expected a FlowMap, got str \(FlowMap"):
            call()


def test_maps_compare_by_identity():
    """Two maps are equal only if they are the same object (their arrays have no single
    truth value), and a map can be a dict key."""
    fm = make_map()
    assert fm == fm and fm != make_map()
    assert {fm: 1}[fm] == 1


def test_atomic_write_leaves_no_temp_files(tmp_path: Path):
    fm = make_map()
    fm.save(tmp_path / "map.npz")
    fm.save(tmp_path / "map.npz")  # overwrite
    fm.to_ros_map(tmp_path / "ros.pgm")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.npz", "ros.pgm", "ros.yaml"]


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path: Path, monkeypatch):
    old = make_map(seed=1)
    path = old.save(tmp_path / "map.npz")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        make_map(seed=2).save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["map.npz"]


@settings(max_examples=40, deadline=None)
@given(
    rows=st.integers(1, 5),
    cols=st.integers(1, 5),
    k=st.integers(1, 4),
    seed=st.integers(0, 2**32 - 1),
    origin=st.tuples(st.floats(-1e4, 1e4, allow_nan=False), st.floats(-1e4, 1e4, allow_nan=False)),
    resolution=st.floats(1e-3, 1e3, allow_nan=False, allow_infinity=False),
    meta=st.dictionaries(
        st.text(max_size=8),
        st.one_of(
            st.none(),
            st.booleans(),
            st.integers(-(2**53), 2**53),
            st.floats(allow_nan=False, allow_infinity=False),
            st.text(max_size=10),
            st.lists(st.integers(-5, 5), max_size=3),
        ),
        max_size=4,
    ),
)
def test_round_trip_random_maps(rows, cols, k, seed, origin, resolution, meta):
    fm = make_map(rows, cols, k, seed=seed, origin=origin, resolution=resolution, meta=meta)
    with tempfile.TemporaryDirectory() as tmp:
        loaded = FlowMap.load(fm.save(Path(tmp) / "m"))
        assert sorted(p.name for p in Path(tmp).iterdir()) == ["m.npz"]
    assert_maps_equal(fm, loaded)


# ---------------------------------------------------------------- bad files


def rewrite(tmp_path: Path, **changes) -> Path:
    """A saved map with arrays replaced (value) or removed (None), written with np.savez."""
    arrays = saved_arrays(make_map().save(tmp_path / "good.npz"))
    for name, value in changes.items():
        if value is None:
            del arrays[name]
        else:
            arrays[name] = value
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


def load_error(path: Path) -> str:
    with pytest.raises(InputError) as exc:
        FlowMap.load(path)
    message = str(exc.value)
    assert message.startswith(f"{path}:"), message
    assert "\n" not in message
    return message


@pytest.mark.parametrize("version", [0, 3, 99])
def test_wrong_format_version(tmp_path: Path, version: int):
    path = rewrite(tmp_path, format_version=np.int64(version))
    message = load_error(path)
    assert "format_version" in message and str(version) in message


@pytest.mark.parametrize("name", ["meta", "mode_weight", "cell_count", "format_version", "origin"])
def test_missing_array(tmp_path: Path, name: str):
    message = load_error(rewrite(tmp_path, **{name: None}))
    assert "missing" in message and name in message


@pytest.mark.parametrize("keep", [0.0, 0.1, 0.5, 0.9, 0.99])
def test_truncated_file(tmp_path: Path, keep: float):
    data = make_map().save(tmp_path / "good.npz").read_bytes()
    path = tmp_path / "cut.npz"
    path.write_bytes(data[: int(len(data) * keep)])
    load_error(path)


@pytest.mark.parametrize("at", [0.1, 0.3, 0.5, 0.8])
def test_bytes_cut_from_the_middle(tmp_path: Path, at: float):
    data = make_map().save(tmp_path / "good.npz").read_bytes()
    i = int(len(data) * at)
    path = tmp_path / "cut.npz"
    path.write_bytes(data[:i] + data[i + 25 :])
    load_error(path)


def test_corrupted_compressed_member(tmp_path: Path):
    # Same length, intact zip directory, garbage inside one deflate stream: zlib.error must
    # not escape FlowMap.load as a non-InputError.
    path = make_map().save(tmp_path / "good.npz")
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("mode_angle.npy")
        assert info.compress_type == zipfile.ZIP_DEFLATED
    data = bytearray(path.read_bytes())
    # Local header: 30 fixed bytes, then file name and extra field (lengths at 26 and 28).
    name_len, extra_len = struct.unpack_from("<HH", data, info.header_offset + 26)
    start = info.header_offset + 30 + name_len + extra_len
    for i in range(start + 2, start + 2 + min(16, info.compress_size - 4)):
        data[i] ^= 0xFF
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(data))
    load_error(bad)


@pytest.mark.parametrize(
    "changes",
    [
        {"mode_speed": np.zeros((3, 4, 2))},
        {"mode_count": np.zeros((3, 4), dtype=np.int64)},
        {"cell_count": np.zeros((4, 3), dtype=np.int64)},
        {"mode_angle": np.zeros((3, 4))},
        {"shape": np.array([4, 3])},
        {"origin": np.array([0.0, 0.0, 0.0])},
        {"resolution": np.float64(-1.0)},
        {"mode_angle": np.full((3, 4, 3), 4.0)},  # not radians in (-pi, pi]
        {"meta": np.str_("{not json")},
    ],
    ids=lambda c: next(iter(c)),
)
def test_inconsistent_arrays(tmp_path: Path, changes):
    load_error(rewrite(tmp_path, **changes))


@pytest.mark.parametrize(
    "changes",
    [
        {"shape": np.array([3, 4, 1])},
        {"shape": np.array([12])},
        {"format_version": np.array([1, 1])},
    ],
    ids=["shape-3", "shape-1", "format_version-2"],
)
def test_wrongly_shaped_header_arrays(tmp_path: Path, changes):
    # Header arrays of the wrong shape must give InputError naming the file, not a bare
    # ValueError/TypeError from unpacking or int().
    load_error(rewrite(tmp_path, **changes))


@pytest.mark.parametrize("kind", ["text", "empty", "npy", "zip", "pickle"])
def test_non_npz_file(tmp_path: Path, kind: str):
    path = tmp_path / "map.npz"
    if kind == "text":
        path.write_text("frame id x y\n1 2 3 4\n", encoding="utf-8")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "npy":
        with path.open("wb") as f:
            np.save(f, np.arange(4.0))
    elif kind == "zip":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("readme.txt", "hello")
    else:
        import pickle

        path.write_bytes(pickle.dumps({"mode_angle": [1, 2]}))
    message = load_error(path)
    assert "allow_pickle" not in message  # numpy's invitation to unpickle is not passed on


def test_missing_file(tmp_path: Path):
    message = load_error(tmp_path / "nope.npz")
    assert "no such" in message
    load_error(tmp_path)  # a folder is not a map file


# ---------------------------------------------------------------- constructor checks


def test_constructor_rejects_inconsistent_arrays():
    fm = make_map()
    parts = (fm.mode_angle, fm.mode_speed, fm.mode_weight, fm.mode_count, fm.cell_count)
    with pytest.raises(InputError, match=r"^mode_angle:"):
        FlowMap(Grid((0, 0), 1, (2, 4)), *parts)
    with pytest.raises(InputError, match=r"^mode_weight:"):
        FlowMap(fm.grid, fm.mode_angle, fm.mode_speed, fm.mode_weight[..., :1], *parts[3:])
    with pytest.raises(InputError, match=r"^cell_count:"):
        FlowMap(fm.grid, *parts[:4], fm.cell_count.T)
    with pytest.raises(InputError, match=r"^mode_angle:"):
        FlowMap(fm.grid, fm.mode_angle - 2 * np.pi, *parts[1:])
    for meta in ({"x": object()}, {"x": np.int64(1)}, {1: "x", "a": 2}):  # save sorts keys
        with pytest.raises(InputError, match=r"^meta: expected a JSON object"):
            FlowMap(fm.grid, *parts, meta=meta)
    present = ~np.isnan(fm.mode_angle)

    def changed(name: str, value: float) -> list[np.ndarray]:
        """The layers with `name` set to `value` at the first mode."""
        layers = dict(zip(("angle", "speed", "weight", "count", "cell_count"), parts, strict=True))
        out = layers[name].astype(np.float64)  # a copy, able to hold fractions
        index = np.argwhere(present)[0]
        out[tuple(index) if name != "cell_count" else tuple(index[:2])] = value
        layers[name] = out
        return list(layers.values())

    for name, value, field in [
        ("speed", -0.5, "mode_speed"),
        ("speed", np.inf, "mode_speed"),
        ("weight", -0.1, "mode_weight"),
        ("weight", 5.0, "mode_weight"),  # a density that no longer integrates to 1
        ("weight", np.nan, "mode_weight"),
        ("count", -1.0, "mode_count"),
        ("count", 2.9, "mode_count"),  # would be truncated to 2
        ("cell_count", -3.0, "cell_count"),
    ]:
        with pytest.raises(InputError, match=rf"^{field}:"):
            FlowMap(fm.grid, *changed(name, value))
    # a cell whose weights sum past 1, each in [0, 1]
    weight = np.where(present, 0.9, np.nan)
    with pytest.raises(InputError, match=r"^mode_weight: .*sum"):
        FlowMap(fm.grid, fm.mode_angle, fm.mode_speed, weight, *parts[3:])
    # a mode without a speed (the baseline maps' directions) and whole float counts pass
    speed = np.where(present, np.nan, np.nan)
    FlowMap(
        fm.grid, fm.mode_angle, speed, fm.mode_weight, fm.mode_count.astype(float), fm.cell_count
    )


def test_modes_at_refuses_poses_and_puts_nan_points_off_the_map():
    fm = make_map()
    with pytest.raises(InputError, match=r"^xy: expected points \(x, y\), shape \(N, 2\)"):
        fm.modes_at(np.zeros((2, 3)))  # particle poses, not points
    angle, _ = fm.modes_at([[np.nan, 0.0], [0.25, 3.5]])
    assert np.all(np.isnan(angle[0])) and np.array_equal(angle[1], fm.mode_angle[2, 3])
    assert fm.modes_at(np.zeros((0, 2)))[0].shape == (0, fm.max_modes)


def test_modes_at_off_grid_is_nan():
    fm = make_map()
    angle, weight = fm.modes_at([[-1.5 + 0.25, 2.25 + 0.25], [-100.0, 0.0], [0.25, 3.5]])
    np.testing.assert_array_equal(angle[0], fm.mode_angle[0, 0])
    np.testing.assert_array_equal(weight[0], fm.mode_weight[0, 0])
    assert np.all(np.isnan(angle[1])) and np.all(np.isnan(weight[1]))
    np.testing.assert_array_equal(angle[2], fm.mode_angle[3 - 1, 3])


# ---------------------------------------------------------------- ROS export


def read_pgm(path: Path) -> np.ndarray:
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while not data[end : end + 1].isspace():
            end += 1
        tokens.append(data[pos:end])
        pos = end
    pos += 1  # the single whitespace after maxval
    magic, width, height, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    assert magic == b"P5"
    assert maxval == 255
    body = data[pos:]
    assert len(body) == width * height
    return np.frombuffer(body, dtype=np.uint8).reshape(height, width)


def read_yaml(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            key, _, value = line.partition(":")
            out[key.strip()] = value.strip()
    return out


def test_to_ros_map_pgm_and_yaml(tmp_path: Path):
    rows, cols = 3, 5
    cell_count = np.zeros((rows, cols), dtype=np.int64)
    cell_count[0, 0] = 4  # south-west corner
    cell_count[2, 4] = 1  # north-east corner
    cell_count[1, 2] = 7
    k = 2
    nan = np.full((rows, cols, k), np.nan)
    fm = FlowMap(
        Grid((-2.5, 10.0), 0.25, (rows, cols)), nan, nan, nan, np.zeros((rows, cols, k)), cell_count
    )
    pgm, yaml = fm.to_ros_map(tmp_path / "traversable.pgm")
    assert pgm == tmp_path / "traversable.pgm"
    assert yaml == tmp_path / "traversable.yaml"

    img = read_pgm(pgm)
    assert img.shape == (rows, cols)
    assert set(np.unique(img)) <= {205, 254}
    np.testing.assert_array_equal(img, np.where(cell_count > 0, 254, 205)[::-1])
    assert img[0, 4] == 254 and img[2, 0] == 254  # top row is the northernmost grid row
    assert img[0, 0] == 205 and img[2, 4] == 205

    meta = read_yaml(yaml)
    assert meta["image"] == "traversable.pgm"
    assert meta["mode"] == "trinary"
    assert float(meta["resolution"]) == 0.25
    origin = [float(v) for v in meta["origin"].strip("[]").split(",")]
    assert origin == [-2.5, 10.0, 0.0]
    assert int(meta["negate"]) == 0


def test_to_ros_map_suffix_and_no_temp_files(tmp_path: Path):
    fm = make_map()
    pgm, yaml = fm.to_ros_map(tmp_path / "out" / "floor")
    assert pgm.name == "floor.pgm" and yaml.name == "floor.yaml"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["floor.pgm", "floor.yaml"]
    img = read_pgm(pgm)
    np.testing.assert_array_equal(img, np.where(fm.cell_count > 0, 254, 205)[::-1])


def test_saved_file_gets_ordinary_permissions(tmp_path):
    obs = observations_from_tracks(two_lane_corridor(n_pedestrians=20))
    path = CrowdMapper().fit(obs).flow_map().save(tmp_path / "m.npz")
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_figures_reports_and_animations_are_written_whole_or_not_at_all(tmp_path: Path):
    from crowdmap._files import atomic_path, save_figure, write_text
    from matplotlib.figure import Figure

    figure, report = tmp_path / "f.png", tmp_path / "report.md"
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    save_figure(fig, figure, dpi=50)
    write_text(report, "old")
    kept = figure.read_bytes()
    assert kept[:4] == b"\x89PNG"

    def broken(*args, **kwargs):
        raise RuntimeError("renderer failed")

    fig.savefig = broken  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="renderer failed"):
        save_figure(fig, figure, dpi=50)
    with pytest.raises(RuntimeError, match="encoder failed"), atomic_path(tmp_path / "v.gif") as p:
        p.write_bytes(b"GIF8 half")
        raise RuntimeError("encoder failed")
    assert figure.read_bytes() == kept and report.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png", "report.md"]
    with atomic_path(tmp_path / "v.gif") as p:
        p.write_bytes(b"GIF89a")
    assert (tmp_path / "v.gif").read_bytes() == b"GIF89a"
