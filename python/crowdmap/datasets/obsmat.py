"""Reader for the ETH/UCY ``obsmat.txt`` format.

Eight whitespace-separated columns per row, one row per pedestrian per annotated frame::

    frame  ped_id  pos_x  pos_z  pos_y  v_x  v_z  v_y

The ground plane is (pos_x, pos_y) = columns 3 and 5, in metres; the z columns are 0.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from crowdmap._validation import positive
from crowdmap.datasets._table import read_table, tracks_from_rows
from crowdmap.tracks import Tracks


def read_obsmat(path: str | PathLike[str], frame_rate: float = 25.0) -> Tracks:
    """Read an ETH/UCY ``obsmat.txt`` file.

    Parameters
    ----------
    path
        The file, or a folder holding ``obsmat.txt``.
    frame_rate
        Video frames per second that the frame numbers count, Hz (25 for ETH and UCY,
        whose annotations every 10 frames are 0.4 s apart).

    Returns
    -------
    Tracks
        Time in seconds from the file's first frame, positions in metres.

    Raises
    ------
    InputError
        ``file:line: ...`` for malformed rows, non-finite values or time going backwards
        within a track; ``file: ...`` for an empty file or implausible speeds.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "obsmat.txt"
    rate = positive(frame_rate, "frame_rate")
    values, lines = read_table(p, 8, "obsmat: frame ped_id pos_x pos_z pos_y v_x v_z v_y")
    return tracks_from_rows(p, values[:, 0], values[:, 1], values[:, [2, 4]], lines, rate)
