"""Whitespace-separated numeric tables with line-accurate errors (internal)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from crowdmap.errors import file_error
from crowdmap.tracks import Tracks

# A pedestrian's median walking speed above this means the units or frame rate are wrong.
MAX_MEDIAN_SPEED = 3.0  # m/s
#: Ids are read as floats, which hold every integer below 2^53 exactly (2^53 + 1 reads as
#: 2^53): ids from this magnitude on are refused.
_MAX_ID = float(2**53)


def read_table(
    path: Path, ncols: int | tuple[int, ...], what: str, delimiter: str | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Parse `path` as rows of exactly `ncols` finite numbers (one of `ncols`, if a tuple;
    every row as many as the first).

    Fields are separated by whitespace, or by `delimiter` (surrounding spaces ignored).
    Blank lines and lines starting with ``#`` are skipped.

    Returns
    -------
    values : ndarray, shape (N, ncols)
    lines : ndarray of int64, shape (N,)
        1-based line number of each row, for error messages.

    Raises
    ------
    InputError
        ``path:line: ...`` for a row with the wrong column count or a non-finite or
        non-numeric value, or ``path: ...`` for a file with no rows.
    """
    try:
        text = path.read_text(encoding="utf-8-sig")  # a leading byte-order mark is dropped
    except UnicodeDecodeError:
        raise file_error(path, None, f"expected a text file ({what})") from None
    except OSError as exc:
        raise file_error(path, None, f"cannot read ({exc.strerror}); expected {what}") from None
    allowed = (ncols,) if isinstance(ncols, int) else tuple(ncols)
    rows: list[list[float]] = []
    lines: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split() if delimiter is None else [f.strip() for f in line.split(delimiter)]
        if len(fields) not in allowed or (rows and len(fields) != len(rows[0])):
            expected = len(rows[0]) if rows else " or ".join(map(str, allowed))
            raise file_error(
                path, number, f"expected {expected} columns ({what}), got {len(fields)}"
            )
        try:
            if any("_" in f for f in fields):  # Python's float() reads "1_0" as 10
                raise ValueError
            values = [float(f) for f in fields]
        except ValueError:
            raise file_error(
                path, number, f"expected numbers ({what}), got {line.strip()!r}"
            ) from None
        if not all(np.isfinite(values)):
            raise file_error(path, number, f"expected finite numbers, got {line.strip()!r}")
        rows.append(values)
        lines.append(number)
    if not rows:
        raise file_error(path, None, f"no data rows (expected {what})")
    return np.asarray(rows, dtype=np.float64), np.asarray(lines, dtype=np.int64)


def tracks_from_rows(
    path: Path,
    frames: NDArray[np.float64],
    ids: NDArray[np.float64],
    xy: NDArray[np.float64],
    lines: NDArray[np.int64],
    frame_rate: float,
    clock: float | None = None,
) -> Tracks:
    """Check ids and frame order row by row, convert frames to seconds and sort.

    Time is ``(frame - first frame of the file) / frame_rate``. Within one pedestrian the
    frames must strictly increase in file order. `clock` is the tracks' `Tracks.clock`.
    """
    if np.any(ids != np.round(ids)):
        bad = int(np.flatnonzero(ids != np.round(ids))[0])
        raise file_error(
            path, int(lines[bad]), f"expected an integer pedestrian id, got {ids[bad]}"
        )
    # ids are read as floats: beyond 2^53 two ids can round to one, and beyond 2^63 cast
    if np.any(np.abs(ids) >= _MAX_ID):
        bad = int(np.flatnonzero(np.abs(ids) >= _MAX_ID)[0])
        raise file_error(
            path, int(lines[bad]), f"pedestrian id {ids[bad]:.17g}: expected one below 2^53"
        )
    pid = ids.astype(np.int64)
    order = np.lexsort((np.arange(pid.size), pid))  # by id, then file order
    same = pid[order][1:] == pid[order][:-1]
    back = same & (frames[order][1:] <= frames[order][:-1])
    if np.any(back):
        first = np.flatnonzero(back)[0]
        at, before = order[1:][first], order[:-1][first]
        raise file_error(
            path,
            int(lines[at]),
            f"time goes backwards or repeats for pedestrian {pid[at]} "
            f"(frame {float(frames[at])!r} after {float(frames[before])!r} on line "
            f"{int(lines[before])}); expected increasing frames per track",
        )
    t = (frames - frames.min()) / frame_rate
    tracks = Tracks(pid[order], t[order], xy[order], source=str(path), clock=clock)
    _check_speed(path, tracks, frame_rate)
    return tracks


def _check_speed(path: Path, tracks: Tracks, frame_rate: float) -> None:
    """Reject data whose median pedestrian speed is implausible (wrong units or frame rate)."""
    same = tracks.id[1:] == tracks.id[:-1]
    if not np.any(same):
        return
    step = np.hypot(*np.diff(tracks.xy, axis=0)[same].T) / np.diff(tracks.t)[same]
    median = float(np.median(step))
    if median > MAX_MEDIAN_SPEED:
        raise file_error(
            path,
            None,
            f"median pedestrian speed is {median:.2f} m/s at a frame rate of {frame_rate:g} Hz; "
            f"expected positions in metres and a frame rate that makes it below "
            f"{MAX_MEDIAN_SPEED:g} m/s",
        )
