"""Readers for recorded crowds. Each returns `crowdmap.tracks.Tracks`."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from crowdmap.datasets.atc import read_atc
from crowdmap.datasets.fidxy import read_fidxy
from crowdmap.datasets.obsmat import read_obsmat
from crowdmap.datasets.thor import read_thor
from crowdmap.errors import InputError, file_error
from crowdmap.tracks import Tracks

#: The one-file CSV formats: their reader and what the file is.
CSV_READERS = {"atc": (read_atc, "an ATC CSV"), "thor": (read_thor, "a THÖR CSV")}

#: Formats `read_tracks` understands.
FORMATS = ("obsmat", "fidxy", "atc", "thor", "rosbag")

__all__ = ["FORMATS", "read_atc", "read_fidxy", "read_obsmat", "read_thor", "read_tracks"]


def read_tracks(
    path: str | PathLike[str],
    format: str = "obsmat",
    frame_rate: float | None = None,
    people_topic: str | None = None,
    odometry_topic: str | None = None,
    frame: str | None = None,
) -> Tracks:
    """Read a recording in one of `FORMATS`.

    Parameters
    ----------
    path
        The file (for ``obsmat``, also a folder holding ``obsmat.txt``).
    format
        ``"obsmat"`` (ETH/UCY 8 columns), ``"fidxy"`` (``frame id x y``), ``"atc"``
        (the ATC shopping-centre CSV, `read_atc`), ``"thor"`` (THÖR / THÖR-MAGNI
        motion capture, `read_thor`) or ``"rosbag"`` (a ROS 2 bag's tracked
        people in its odometry frame, `crowdmap.datasets.rosbag.read_rosbag`; needs the
        ``ros`` extra).
    frame_rate
        Frame numbers per second, Hz. Optional for ``obsmat`` (default 25), required for
        ``fidxy``, refused for ``atc``, ``thor`` and ``rosbag`` (their time is in seconds).
    people_topic, odometry_topic, frame
        ``rosbag`` only: the topics to read and the frame to return the people in (see
        `crowdmap.datasets.rosbag.read_rosbag`).

    Raises
    ------
    InputError
        For an unknown format, a missing file, a missing frame rate or malformed data.
    """
    p = Path(path)
    if format not in FORMATS:
        raise InputError(f"format: expected one of {', '.join(FORMATS)}, got {format!r}")
    if not p.exists():
        raise file_error(p, None, "no such file or folder")
    if format != "rosbag" and (people_topic, odometry_topic, frame) != (None, None, None):
        raise InputError(f"{p}: topics and frames are for the rosbag format, not {format!r}")
    if format in ("atc", "thor", "rosbag") and frame_rate is not None:
        raise InputError(f"{p}: the {format} format's time is in seconds; drop the frame rate")
    if format == "obsmat":
        if p.is_dir() and not (p / "obsmat.txt").exists() and (p / "metadata.yaml").is_file():
            raise file_error(
                p,
                None,
                "a ROS 2 bag (it holds metadata.yaml), not an ETH/UCY folder; read it "
                "with the rosbag format (--format rosbag)",
            )
        try:
            return read_obsmat(p) if frame_rate is None else read_obsmat(p, frame_rate)
        except InputError as exc:
            if p.suffix.lower() != ".csv":
                raise
            # the default format is ETH/UCY's; a CSV file is most likely ATC's or THÖR's
            hint = "for a CSV file give its format (--format atc or thor)"
            raise InputError(f"{exc}; {hint}") from None
    if format == "rosbag":
        from crowdmap.datasets.rosbag import read_rosbag

        return read_rosbag(p, people_topic, odometry_topic, frame=frame).tracks
    if format in CSV_READERS:
        reader, what = CSV_READERS[format]
        if p.is_dir():
            raise file_error(p, None, f"is a folder; expected {what} file")
        return reader(p)
    if frame_rate is None:
        raise InputError(
            f"{p}: the fidxy format has no fixed time step; give the frame rate (Hz) "
            "explicitly (frame_rate, or --frame-rate on the command line)"
        )
    return read_fidxy(p, frame_rate)
