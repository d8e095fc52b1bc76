"""Reader for THÖR motion-capture recordings (Rudenko et al., RA-L 2020; THÖR-MAGNI,
Schreiter et al., IJRR 2024): the participants' helmets tracked at 100 Hz.

The layout, as the datasets publish it (THÖR-MAGNI's CSV, and THÖR's tab-separated
export of the motion-capture software, which this reader takes too):

- metadata rows (``KEY,value,...``) up to a header row whose first field is ``Frame``;
- the header: ``Frame``, optionally ``Time`` (s), then per tracked body its markers'
  coordinates, ``<body> - <n> X`` / ``Y`` / ``Z``, and/or 6-DoF centroid columns
  ``<body> Centroid_X`` / ``_Y`` / ``_Z``;
- one row per frame, positions in millimetres. A marker the system did not see is an
  empty field or NaN, or (in THÖR's export) 0 in all three coordinates.

People are the bodies whose names start with ``Helmet`` (the robot and the carried
objects are other bodies). A person's position in a frame is its centroid where the file
has one, else the mean of its markers seen in that frame; a frame in which none is seen is
a gap in that person's track. Time is the ``Time`` column, else ``Frame / 100`` s, from the
first row. A frame number repeated on consecutive rows (a known artefact of the release) is
read once, from its first row; any other step back in time is an error.

Written from the published description of the format (and the dataset's own tools);
``../shared`` holds no THÖR file to check it against.
"""

from __future__ import annotations

import io
import re
from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from crowdmap.datasets._table import tracks_from_rows
from crowdmap.errors import file_error
from crowdmap.tracks import Tracks

#: The motion-capture rate of THÖR and THÖR-MAGNI, Hz (time from frames without ``Time``).
FRAME_RATE = 100.0
#: Bodies whose names start with this are people.
PERSON_PREFIX = "Helmet"

_MARKER = re.compile(r"^(?P<body>.+?) - (?P<marker>\S+) (?P<axis>[XYZ])$")
_CENTROID = re.compile(r"^(?P<body>\S+) Centroid_(?P<axis>[XYZ])$")


def read_thor(path: str | PathLike[str]) -> Tracks:
    """Read a THÖR or THÖR-MAGNI recording (see the module docstring).

    Returns
    -------
    Tracks
        One track per helmet (ids in the order of the header), positions in metres,
        time in seconds from the first row.

    Raises
    ------
    InputError
        ``path:line: ...`` for a row with another field count than the header, a value
        that is not a number or is infinite, time that goes back, a column named twice
        in the header; ``path: ...`` for a file without the ``Frame`` header row, without
        helmets (naming the bodies it has), with a helmet whose centroid lacks an axis
        and which has no markers, or whose helmets are never seen.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise file_error(p, None, "expected a text file (THÖR CSV)") from None
    except OSError as exc:
        raise file_error(p, None, f"cannot read ({exc.strerror}); expected a THÖR CSV") from None
    lines = text.splitlines()
    at = next((i for i, line in enumerate(lines) if re.match(r"^\s*Frame\s*[,\t]", line)), None)
    if at is None:
        raise file_error(p, None, "no header row starting with Frame (expected a THÖR CSV)")
    delimiter = "\t" if "\t" in lines[at] else ","
    header = [h.strip() for h in lines[at].split(delimiter)]
    twice = next((h for k, h in enumerate(header) if h in header[:k]), None)
    if twice is not None:
        raise file_error(p, at + 1, f"column {twice!r} appears twice in the header")
    values, numbers = _rows(p, lines, at, delimiter, len(header))
    if np.any(np.isinf(values)):
        row = int(np.flatnonzero(np.any(np.isinf(values), axis=1))[0])
        raise file_error(p, int(numbers[row]), "expected finite numbers or empty fields, got inf")
    columns = {name: k for k, name in enumerate(header)}
    xyz = _people(p, header, values)
    frame = values[:, columns["Frame"]]
    time = values[:, columns["Time"]] if "Time" in columns else frame / FRAME_RATE
    if not np.all(np.isfinite(time)):
        bad = int(np.flatnonzero(~np.isfinite(time))[0])
        raise file_error(p, int(numbers[bad]), "expected a time in every row")
    keep = np.concatenate(([True], frame[1:] != frame[:-1]))  # a repeated frame: its first
    time, xyz, numbers = time[keep], xyz[:, keep], numbers[keep]
    back = np.flatnonzero(np.diff(time) <= 0)
    if back.size:
        row = int(back[0]) + 1
        raise file_error(
            p,
            int(numbers[row]),
            f"time {time[row]:g} s after {time[row - 1]:g} s; expected increasing",
        )
    if not np.any(np.all(np.isfinite(xyz), axis=2)):
        raise file_error(p, None, "no helmet is ever seen (every position empty, NaN or 0)")
    ids, times, xy, rows = [], [], [], []
    for person in range(xyz.shape[0]):
        seen = np.all(np.isfinite(xyz[person]), axis=1)
        ids.append(np.full(np.count_nonzero(seen), float(person)))
        times.append(time[seen])
        xy.append(xyz[person, seen, :2] * 1e-3)
        rows.append(numbers[seen])
    return tracks_from_rows(
        p,
        np.concatenate(times) - time[0],
        np.concatenate(ids),
        np.concatenate(xy),
        np.concatenate(rows),
        1.0,
    )


def _rows(
    p: Path, lines: list[str], at: int, delimiter: str, width: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The data rows after the header line `at` as floats (empty fields NaN), shape
    (F, width), and their 1-based line numbers."""
    numbers = [k + 1 for k in range(at + 1, len(lines)) if lines[k].strip()]
    body = [lines[k - 1] for k in numbers]
    for number, text in zip(numbers, body, strict=True):
        if text.count(delimiter) != width - 1:
            got = text.count(delimiter) + 1
            raise file_error(p, number, f"expected {width} fields as in the header, got {got}")
    if not body:
        raise file_error(p, None, "no data rows after the header")
    # empty fields (unseen markers) as nan, for numpy's parser
    empty = re.compile(
        rf"(?<=^)(?={re.escape(delimiter)})|(?<={re.escape(delimiter)})(?={re.escape(delimiter)}|$)"
    )
    filled = "\n".join(empty.sub("nan", line) for line in body)
    try:
        values = np.loadtxt(io.StringIO(filled), delimiter=delimiter, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        found = re.search(r"string '(.*)' to float64 at row (\d+), column (\d+)", str(exc))
        if found is None:
            raise file_error(p, None, f"expected numbers ({exc})") from None
        row, column = int(found.group(2)), int(found.group(3))  # numpy's: 0- and 1-based
        where = numbers[row] if row < len(numbers) else None
        raise file_error(
            p, where, f"field {column}: expected a number, got {found.group(1)!r}"
        ) from None
    return values, np.asarray(numbers, dtype=np.int64)


def _people(p: Path, header: list[str], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each helmet's position per row, shape (people, F, 3) mm, NaN where unseen."""
    markers: dict[str, dict[str, dict[str, int]]] = {}
    centroids: dict[str, dict[str, int]] = {}
    for k, name in enumerate(header):
        if m := _CENTROID.match(name):
            centroids.setdefault(m["body"], {})[m["axis"]] = k
        elif m := _MARKER.match(name):
            markers.setdefault(m["body"], {}).setdefault(m["marker"], {})[m["axis"]] = k
    bodies = list(dict.fromkeys([*markers, *centroids]))
    people = [b for b in bodies if b.startswith(PERSON_PREFIX)]
    if not people:
        have = ", ".join(bodies) or "none"
        raise file_error(p, None, f"no {PERSON_PREFIX}* bodies (people); the file has: {have}")
    out = np.full((len(people), values.shape[0], 3), np.nan)
    for i, body in enumerate(people):
        if set(centroids.get(body, {})) == {"X", "Y", "Z"}:
            out[i] = values[:, [centroids[body][a] for a in "XYZ"]]
            continue
        if not markers.get(body):
            raise file_error(p, None, f"{body}: its centroid lacks some of X, Y, Z, and no marker")
        stack = []
        for marker, axes in markers.get(body, {}).items():
            if set(axes) != {"X", "Y", "Z"}:
                raise file_error(p, None, f"marker {body} - {marker} lacks some of X, Y, Z")
            position = values[:, [axes[a] for a in "XYZ"]]
            lost = np.all(position == 0, axis=1, keepdims=True)
            stack.append(np.where(lost, np.nan, position))
        with np.errstate(invalid="ignore"):
            seen = np.isfinite(np.stack(stack))
            total = np.where(seen, np.stack(stack), 0.0).sum(axis=0)
            count = seen.sum(axis=0)
            out[i] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return out


__all__ = ["FRAME_RATE", "PERSON_PREFIX", "read_thor"]
