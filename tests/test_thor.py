"""THÖR / THÖR-MAGNI motion capture: helmets become tracks; bad files are one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _cli import crowdmap
from crowdmap import InputError
from crowdmap.datasets import read_thor, read_tracks

MAGNI_HEADER = (
    "FILE_ID,Scenario_1_run_1\nN_BODIES,3\nMARKER_NAMES,Helmet_1 - 1,Helmet_1 - 2,DARKO_Robot - 1\n"
)


def _magni(tmp_path: Path, rows: list[str], name: str = "magni.csv") -> Path:
    """A THÖR-MAGNI-like CSV: metadata, the header, `rows`. Helmet_1 has two markers,
    Helmet_2 a 6-DoF centroid, the robot one marker."""
    columns = ["Frame", "Time"]
    columns += [f"Helmet_1 - {m} {a}" for m in (1, 2) for a in "XYZ"]
    columns += [f"Helmet_2 Centroid_{a}" for a in "XYZ"]
    columns += [f"DARKO_Robot - 1 {a}" for a in "XYZ"]
    path = tmp_path / name
    path.write_text(MAGNI_HEADER + ",".join(columns) + "\n" + "\n".join(rows) + "\n")
    return path


# frame, time, helmet 1 (two markers), helmet 2 (centroid), robot; mm
ROWS = [
    "0,0.00,1000,2000,1700,1200,2000,1700,5000,0,1600,9,9,9",
    "1,0.01,1010,2000,1700,1210,2000,1700,5000,10,1600,9,9,9",
    "1,0.01,1010,2000,1700,1210,2000,1700,5000,10,1600,9,9,9",  # a repeated frame
    "2,0.02,,,,1220,2000,1700,,,,9,9,9",  # one marker lost, helmet 2 unseen
    "3,0.03,nan,nan,nan,nan,nan,nan,5000,30,1600,9,9,9",  # helmet 1 unseen
]


def test_helmets_become_tracks_in_metres(tmp_path: Path):
    tracks = read_thor(_magni(tmp_path, ROWS))
    one, two = (tracks.xy[tracks.id == k] for k in (0, 1))
    np.testing.assert_allclose(tracks.t[tracks.id == 0], [0.0, 0.01, 0.02])
    np.testing.assert_allclose(one, [[1.1, 2.0], [1.11, 2.0], [1.22, 2.0]])  # marker mean
    np.testing.assert_allclose(tracks.t[tracks.id == 1], [0.0, 0.01, 0.03])
    np.testing.assert_allclose(two, [[5.0, 0.0], [5.0, 0.01], [5.0, 0.03]])
    assert set(tracks.id.tolist()) == {0, 1}  # not the robot
    assert len(read_tracks(tmp_path / "magni.csv", "thor").t) == 6


def test_thors_tab_export_with_zeros_for_lost_markers_and_no_time_column(tmp_path: Path):
    columns = [
        "Frame",
        *[f"Helmet_3 - 1 {a}" for a in "XYZ"],
        *[f"Helmet_3 - 2 {a}" for a in "XYZ"],
    ]
    rows = [
        "10\t200\t0\t1700\t210\t0\t1700",
        "11\t0\t0\t0\t215\t0\t1700",
        "12\t210\t0\t1700\t220\t0\t1700",
    ]
    path = tmp_path / "thor.tsv"
    path.write_text(
        "NO_OF_FRAMES\t3\nFREQUENCY\t100\n" + "\t".join(columns) + "\n" + "\n".join(rows) + "\n"
    )
    tracks = read_thor(path)
    np.testing.assert_allclose(tracks.t, [0.0, 0.01, 0.02])  # frames at 100 Hz
    np.testing.assert_allclose(tracks.xy[:, 0], [0.205, 0.215, 0.215])  # the zeros are lost


def test_a_map_from_a_thor_file(tmp_path: Path):
    # one helmet walking east at 1 m/s for 10 s, at 100 Hz
    rows = [
        f"{k},{k / 100:.2f},{1000 + 10 * k},2000,1700,{1000 + 10 * k},2000,1700,,,,,,"
        for k in range(1001)
    ]
    res = crowdmap("map", _magni(tmp_path, rows), "--format", "thor", "--out", tmp_path / "m.npz")
    assert res.returncode == 0, res.stderr
    assert "9 observations" in res.stdout or "10 observations" in res.stdout, res.stdout


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        (
            ["0,0.0,1,2,3,1,2,3,4,5,6,7,8"],
            r"magni.csv:5: expected 14 fields as in the header, got 13",
        ),
        (["0,0.0,1,2,3,1,2,3,4,5,6,7,8,x"], r"magni.csv:5: field 14: expected a number, got 'x'"),
        (
            [*ROWS[:2], "2,0.005" + ROWS[3][6:]],
            r"magni.csv:7: time 0.005 s after 0.01 s; expected increasing",
        ),
        ([], r"magni.csv: no data rows after the header"),
        (["0,0.0,inf,2,3,1,2,3,4,5,6,7,8,9"], r"magni.csv:5: expected finite numbers"),
        (["0,0.00,,,,,,,,,,9,9,9"], r"magni.csv: no helmet is ever seen"),
    ],
)
def test_bad_rows_name_the_line(tmp_path: Path, rows, message):
    with pytest.raises(InputError, match=message):
        read_thor(_magni(tmp_path, rows))


def test_bad_files_are_one_line(tmp_path: Path):
    other = tmp_path / "other.csv"
    other.write_text("time,id,x,y\n1,2,3,4\n")
    with pytest.raises(InputError, match="no header row starting with Frame"):
        read_thor(other)
    robot = tmp_path / "robot.csv"
    robot.write_text(
        "Frame,Time,DARKO_Robot - 1 X,DARKO_Robot - 1 Y,DARKO_Robot - 1 Z\n0,0,1,2,3\n"
    )
    with pytest.raises(
        InputError, match=r"no Helmet\* bodies \(people\); the file has: DARKO_Robot"
    ):
        read_thor(robot)
    half = tmp_path / "half.csv"
    half.write_text("Frame,Time,Helmet_1 Centroid_X,Helmet_1 Centroid_Y\n0,0,1000,2000\n")
    with pytest.raises(InputError, match=r"half.csv: Helmet_1: its centroid lacks some of X"):
        read_thor(half)
    twice = tmp_path / "twice.csv"
    columns = "Frame,Time,Helmet_1 Centroid_X,Helmet_1 Centroid_Y,Helmet_1 Centroid_Z"
    twice.write_text(f"{columns},Helmet_1 Centroid_X\n0,0,1000,2000,1700,0\n")
    with pytest.raises(InputError, match=r"twice.csv:1: column 'Helmet_1 Centroid_X' appears"):
        read_thor(twice)
    res = crowdmap(
        "map", other, "--format", "thor", "--frame-rate", "100", "--out", tmp_path / "m.npz"
    )
    assert res.returncode == 2 and "drop the frame rate" in res.stderr
