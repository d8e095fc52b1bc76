"""Dataset readers: the shared ETH/UCY recordings and line-accurate errors for bad files."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from crowdmap import InputError, Tracks
from crowdmap.datasets import read_fidxy, read_obsmat, read_tracks

# README table: pedestrians, duration (s), extent (x_min, x_max, y_min, y_max), median speed.
README = {
    "hotel": (390, 722.0, (-3.3, 4.4, -10.3, 4.3), 1.27),
    "zara01": (148, 360.0, (-7.4, 6.4, 5.0, 20.7), 1.19),
    "zara02": (204, 420.0, (-8.4, 6.4, -10.7, 5.2), 1.04),
}
# The README rounds extents to 0.1 m, so a true bound may lie up to 0.05 m beyond them.
EXTENT_ROUNDING = 0.05 + 1e-9


def obsmat_row(frame: float, pid: float, x: float, y: float) -> str:
    """One obsmat line: frame ped_id pos_x pos_z pos_y v_x v_z v_y."""
    return f"{frame} {pid} {x} 0.0 {y} 0.0 0.0 0.0"


def walker_rows(pid: int, n: int = 5, first_frame: int = 0, step_m: float = 0.5) -> list[str]:
    """A pedestrian walking +x at step_m per 10 frames (0.4 s at 25 fps)."""
    return [obsmat_row(first_frame + 10 * i, pid, step_m * i, 1.0) for i in range(n)]


def write(tmp_path: Path, lines: list[str], name: str = "obsmat.txt") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def assert_one_line_error(exc: pytest.ExceptionInfo[InputError], path: Path, line: int | None):
    message = str(exc.value)
    assert "\n" not in message, message
    prefix = f"{path}:{line}:" if line is not None else f"{path}:"
    assert message.startswith(prefix), message
    return message


# ---------------------------------------------------------------- shared recordings


@pytest.mark.parametrize("scene", sorted(README))
def test_shared_recording_matches_readme(scene: str, eth_ucy_scene: Callable[[str], Path]):
    path = eth_ucy_scene(scene)
    n_peds, duration, (x_min, x_max, y_min, y_max), median_speed = README[scene]

    tracks = read_tracks(path)

    assert isinstance(tracks, Tracks)
    assert tracks.n_pedestrians == n_peds
    assert abs(tracks.duration - duration) <= 1.0, tracks.duration
    assert tracks.t.min() == 0.0
    x, y = tracks.xy[:, 0], tracks.xy[:, 1]
    assert x.min() >= x_min - EXTENT_ROUNDING and x.max() <= x_max + EXTENT_ROUNDING
    assert y.min() >= y_min - EXTENT_ROUNDING and y.max() <= y_max + EXTENT_ROUNDING
    # The extent is reached, not just bounded (the README values are the rounded true ones).
    assert x.min() <= x_min + EXTENT_ROUNDING and x.max() >= x_max - EXTENT_ROUNDING
    assert y.min() <= y_min + EXTENT_ROUNDING and y.max() >= y_max - EXTENT_ROUNDING
    # Annotations every 0.4 s; sorted by (id, t).
    same = tracks.id[1:] == tracks.id[:-1]
    steps = np.diff(tracks.t)[same]
    assert np.median(steps) == pytest.approx(0.4)
    assert np.all(steps > 0)
    speed = np.hypot(*np.diff(tracks.xy, axis=0)[same].T) / steps
    assert np.median(speed) == pytest.approx(median_speed, abs=0.1)


@pytest.mark.parametrize("scene", sorted(README))
def test_shared_recording_folder_and_file_agree(scene: str, eth_ucy_scene: Callable[[str], Path]):
    path = eth_ucy_scene(scene)
    from_folder = read_obsmat(path.parent)
    from_file = read_tracks(path, format="obsmat", frame_rate=25.0)
    np.testing.assert_array_equal(from_folder.id, from_file.id)
    np.testing.assert_array_equal(from_folder.t, from_file.t)
    np.testing.assert_array_equal(from_folder.xy, from_file.xy)
    assert from_file.source == str(path)


# ---------------------------------------------------------------- well-formed small files


def test_obsmat_small_file_times_positions_and_sorting(tmp_path: Path):
    # Interleaved by frame, as the real files are; ground plane is columns 3 and 5.
    lines = [
        "# a comment line",
        obsmat_row(100, 2, 5.0, -1.0),
        obsmat_row(100, 1, 0.0, 0.0),
        "",
        obsmat_row(110, 2, 5.4, -1.0),
        obsmat_row(110, 1, 0.5, 0.0),
        obsmat_row(120, 1, 1.0, 0.0),
    ]
    tracks = read_obsmat(write(tmp_path, lines))
    np.testing.assert_array_equal(tracks.id, [1, 1, 1, 2, 2])
    np.testing.assert_allclose(tracks.t, [0.0, 0.4, 0.8, 0.0, 0.4])
    np.testing.assert_array_equal(tracks.xy, [[0, 0], [0.5, 0], [1, 0], [5, -1], [5.4, -1]])


def test_fidxy_small_file_gives_times_for_frame_rate(tmp_path: Path):
    # Frames step by 1 every 0.4 s (frame rate 2.5 Hz); time counts from the file's first frame.
    lines = [
        "7 1 0.0 0.0",
        "7 2 3.0 3.0",
        "8 1 0.5 0.0",
        "8 2 3.0 2.5",
        "9 1 1.0 0.0",
        "11 2 3.0 1.5",
    ]
    path = write(tmp_path, lines, "tracks.txt")

    tracks = read_fidxy(path, frame_rate=2.5)
    np.testing.assert_array_equal(tracks.id, [1, 1, 1, 2, 2, 2])
    np.testing.assert_allclose(tracks.t, [0.0, 0.4, 0.8, 0.0, 0.4, 1.6], atol=1e-12)
    np.testing.assert_array_equal(tracks.xy[:, 0], [0, 0.5, 1, 3, 3, 3])
    np.testing.assert_array_equal(tracks.xy[:, 1], [0, 0, 0, 3, 2.5, 1.5])

    again = read_tracks(path, format="fidxy", frame_rate=2.5)
    np.testing.assert_array_equal(again.t, tracks.t)
    slower = read_tracks(path, format="fidxy", frame_rate=1.25)
    np.testing.assert_allclose(slower.t, 2 * tracks.t, atol=1e-12)


# ---------------------------------------------------------------- bad files


@pytest.mark.parametrize(
    ("bad_row", "needle"),
    [
        ("10 1 0.5 0.0 1.0 0.0 0.0", "columns"),  # 7 columns
        ("10 1 0.5 0.0 1.0 0.0 0.0 0.0 0.0", "columns"),  # 9 columns
        ("10 1 0.5 0.0 abc 0.0 0.0 0.0", "numbers"),
        ("10 1 0.5 0.0 nan 0.0 0.0 0.0", "finite"),
        ("10 1 inf 0.0 1.0 0.0 0.0 0.0", "finite"),
        ("10 1 0.5 0.0 -inf 0.0 0.0 0.0", "finite"),
        ("10 1 0.5 0.0 1_0 0.0 0.0 0.0", "numbers"),  # float() would read 10
    ],
)
def test_obsmat_bad_row_names_file_and_line(tmp_path: Path, bad_row: str, needle: str):
    lines = [obsmat_row(0, 1, 0.0, 1.0), "# comment", bad_row, obsmat_row(20, 1, 1.0, 1.0)]
    path = write(tmp_path, lines)
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    assert needle in assert_one_line_error(exc, path, 3)


def test_ids_beyond_2_53_are_refused_not_merged(tmp_path: Path):
    """Ids are read as numbers: 9007199254740993 would round onto 9007199254740992 and
    ids past 2^63 would overflow, merging people; such an id is refused with its line."""
    lines = ["0 9007199254740991 0.0 0.0", "1 9007199254740991 0.4 0.0", "0 9007199254740993 5 0"]
    path = write(tmp_path, lines, "t.txt")
    with pytest.raises(InputError) as exc:
        read_fidxy(path, 2.5)
    assert "expected one below 2^53" in assert_one_line_error(exc, path, 3)


def test_a_byte_order_mark_is_dropped(tmp_path: Path):
    lines = [obsmat_row(0, 1, 0.0, 1.0), obsmat_row(10, 1, 0.5, 1.0)]
    plain, marked = write(tmp_path, lines, "plain.txt"), tmp_path / "bom.txt"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    np.testing.assert_array_equal(read_tracks(marked).xy, read_tracks(plain).xy)


def test_fidxy_bad_column_count_names_file_and_line(tmp_path: Path):
    path = write(tmp_path, ["0 1 0.0 0.0", "1 1 0.4 0.0", "2 1 0.8"], "t.txt")
    with pytest.raises(InputError) as exc:
        read_fidxy(path, 2.5)
    assert "columns" in assert_one_line_error(exc, path, 3)


@pytest.mark.parametrize("repeat", [False, True], ids=["backwards", "repeated"])
def test_frame_going_backwards_or_repeating_names_the_line(tmp_path: Path, repeat: bool):
    lines = [
        obsmat_row(0, 1, 0.0, 1.0),
        obsmat_row(0, 2, 5.0, 1.0),
        obsmat_row(10, 1, 0.5, 1.0),
        obsmat_row(10, 2, 5.5, 1.0),
        obsmat_row(20, 2, 6.0, 1.0),
        obsmat_row(10 if repeat else 5, 1, 1.0, 1.0),  # line 6: pedestrian 1 again
        obsmat_row(30, 2, 6.5, 1.0),
    ]
    path = write(tmp_path, lines)
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    message = assert_one_line_error(exc, path, 6)
    assert "pedestrian 1" in message


def test_frames_out_of_order_across_pedestrians_are_fine(tmp_path: Path):
    # Each track increases; different pedestrians may interleave in any order.
    lines = walker_rows(3, first_frame=50) + walker_rows(1, first_frame=0)
    tracks = read_tracks(write(tmp_path, lines))
    assert tracks.n_pedestrians == 2
    np.testing.assert_allclose(tracks.t[tracks.id == 3], 2.0 + 0.4 * np.arange(5))


def test_non_integer_pedestrian_id_names_the_line(tmp_path: Path):
    path = write(tmp_path, [*walker_rows(1), obsmat_row(0, 2.5, 0.0, 0.0)])
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    assert "id" in assert_one_line_error(exc, path, 6)


@pytest.mark.parametrize("content", ["", "\n\n", "# only a comment\n   \n"])
def test_empty_file_names_the_file(tmp_path: Path, content: str):
    path = tmp_path / "obsmat.txt"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    assert "no data rows" in assert_one_line_error(exc, path, None)


def test_binary_file_names_the_file(tmp_path: Path):
    path = tmp_path / "obsmat.txt"
    path.write_bytes(b"\xff\xfe\x00\x93NUMPY\x80\x81")
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    assert_one_line_error(exc, path, None)


def test_unknown_format_names_the_argument(tmp_path: Path):
    path = write(tmp_path, walker_rows(1))
    with pytest.raises(InputError) as exc:
        read_tracks(path, format="csv")
    message = str(exc.value)
    assert "\n" not in message
    assert message.startswith("format:") and "'csv'" in message
    assert "obsmat" in message and "fidxy" in message


def test_fidxy_without_frame_rate_names_the_file(tmp_path: Path):
    path = write(tmp_path, ["0 1 0.0 0.0", "1 1 0.4 0.0"], "t.txt")
    with pytest.raises(InputError) as exc:
        read_tracks(path, format="fidxy")
    message = assert_one_line_error(exc, path, None)
    assert "frame rate" in message


@pytest.mark.parametrize("rate", [0.0, -25.0, float("nan")])
def test_bad_frame_rate_names_the_argument(tmp_path: Path, rate: float):
    path = write(tmp_path, walker_rows(1))
    with pytest.raises(InputError, match=r"^frame_rate:"):
        read_obsmat(path, frame_rate=rate)
    with pytest.raises(InputError, match=r"^frame_rate:"):
        read_fidxy(write(tmp_path, ["0 1 0 0", "1 1 0.4 0"], "t.txt"), frame_rate=rate)


def test_implausible_speed_positions_in_centimetres(tmp_path: Path):
    # 1.25 m/s walkers written in centimetres: 125 m/s.
    lines = walker_rows(1, step_m=50.0) + walker_rows(2, step_m=50.0)
    path = write(tmp_path, lines)
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    message = assert_one_line_error(exc, path, None)
    assert "speed" in message
    # The same walk in metres is accepted.
    assert (
        read_tracks(write(tmp_path, walker_rows(1) + walker_rows(2), "ok.txt")).n_pedestrians == 2
    )


def test_implausible_speed_wrong_frame_rate_for_fidxy(tmp_path: Path):
    # Frames step by 1 every 0.4 s; claiming 25 Hz makes walkers 31 m/s.
    path = write(tmp_path, [f"{i} 1 {0.5 * i} 0.0" for i in range(6)], "t.txt")
    assert read_fidxy(path, 2.5).n_pedestrians == 1
    with pytest.raises(InputError) as exc:
        read_fidxy(path, 25.0)
    assert "speed" in assert_one_line_error(exc, path, None)


def test_missing_file_names_the_file(tmp_path: Path):
    path = tmp_path / "nope.txt"
    with pytest.raises(InputError) as exc:
        read_tracks(path)
    assert_one_line_error(exc, path, None)


@pytest.mark.parametrize(("fmt", "rate"), [("obsmat", None), ("fidxy", 2.5)])
def test_folder_without_data_file_is_an_input_error(tmp_path: Path, fmt: str, rate: float | None):
    # read_tracks documents "InputError for ... a missing file" and accepts a folder holding
    # obsmat.txt; a folder without one (or a folder given as a fidxy file) must not escape
    # as FileNotFoundError / IsADirectoryError.
    folder = tmp_path / "scene"
    folder.mkdir()
    with pytest.raises(InputError) as exc:
        read_tracks(folder, format=fmt, frame_rate=rate)
    message = str(exc.value)
    assert "\n" not in message and str(folder) in message


def test_a_recording_read_in_the_default_format_by_mistake_says_which_to_give(tmp_path: Path):
    atc = tmp_path / "hour.csv"
    atc.write_text("100.0,7,1.0,2.0,1.0,0.0\n")
    with pytest.raises(InputError, match=r"hour\.csv:1: expected 8 columns .*--format atc or thor"):
        read_tracks(atc)
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(InputError, match=r"bag: a ROS 2 bag .* \(--format rosbag\)"):
        read_tracks(bag)
