"""Reader for the ATC shopping-centre tracks (Brscic et al., IEEE THMS 2013).

Two layouts, told apart by their column count (comma-separated, no header):

- 6 columns ``time id x y speed angle``: the per-hour files of the online CLiFF-map
  release (Zhu et al. 2025), metres and m/s;
- 8 columns ``time id x y z velocity motion_angle facing_angle``: the original ATC CSV,
  positions in millimetres and velocity in mm/s.

``time`` is Unix seconds (with milliseconds). The tracks' time is seconds since the file's
first row, whose Unix time is their `Tracks.clock`. Only the positions are kept: crowdmap
computes each movement from two positions 1 s apart, as for every other recording (the
speed and angle columns are that tracker's own estimates).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from crowdmap.datasets._table import read_table, tracks_from_rows
from crowdmap.tracks import Tracks

#: Column count -> (what the columns are, the factor from the file's units to metres).
LAYOUTS = {
    6: ("time id x y speed angle, m", 1.0),
    8: ("time id x y z velocity motion_angle facing_angle, mm", 1e-3),
}


def read_atc(path: str | PathLike[str]) -> Tracks:
    """Read an ATC track file (see the module docstring).

    Parameters
    ----------
    path
        The CSV file.

    Returns
    -------
    Tracks
        Positions in metres, time in seconds since the first row; ``clock`` the first
        row's Unix time.

    Raises
    ------
    InputError
        ``path:line: ...`` for a row with another column count than 6 or 8 (or than the
        first row), a value that is not a finite number, a pedestrian whose time goes back
        or repeats, or (``path: ...``) an implausible median speed.
    """
    p = Path(path)
    values, lines = read_table(p, tuple(LAYOUTS), "ATC: 6 or 8 columns", delimiter=",")
    _, scale = LAYOUTS[values.shape[1]]
    unix = values[:, 0]
    return tracks_from_rows(
        p, unix, values[:, 1], values[:, 2:4] * scale, lines, 1.0, clock=float(unix.min())
    )
