"""Reader for the common 4-column ``frame id x y`` format.

Copies of ETH/UCY in this format disagree on their time step (some ETH copies are spaced
0.667 s although labelled 0.4 s), so the frame rate is never guessed: the caller states it.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from crowdmap._validation import positive
from crowdmap.datasets._table import read_table, tracks_from_rows
from crowdmap.tracks import Tracks


def read_fidxy(path: str | PathLike[str], frame_rate: float) -> Tracks:
    """Read a ``frame id x y`` file (whitespace-separated, positions in metres).

    Parameters
    ----------
    path
        The file.
    frame_rate
        Frame numbers per second, Hz: time = (frame - first frame) / frame_rate. For a file
        whose frames step by 1 every 0.4 s, 2.5; for frames stepping by 10 at 25 fps, 25.

    Returns
    -------
    Tracks

    Raises
    ------
    InputError
        As `crowdmap.datasets.read_obsmat`.
    """
    p = Path(path)
    rate = positive(frame_rate, "frame_rate")
    values, lines = read_table(p, 4, "frame id x y")
    return tracks_from_rows(p, values[:, 0], values[:, 1], values[:, 2:4], lines, rate)
