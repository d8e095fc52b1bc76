"""Read a ROS ``map_server`` map (a PGM image and its YAML) as an occupancy grid."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from crowdmap.errors import InputError, file_error
from crowdmap.grid import Grid


def read_ros_map(
    path: str | PathLike[str], unknown_occupied: bool = True
) -> tuple[Grid, NDArray[np.bool_]]:
    """Occupancy from a map_server YAML (``image``, ``resolution``, ``origin``,
    ``negate``, ``occupied_thresh``, ``free_thresh``) and its binary PGM (P5, 8-bit).

    A pixel's occupancy probability is ``(255 - value) / 255`` (``value / 255`` with
    ``negate: 1``): above ``occupied_thresh`` it is occupied, below ``free_thresh`` free,
    in between unknown. The image's top row is the map's northern edge.

    Parameters
    ----------
    path
        The YAML file.
    unknown_occupied
        Whether unknown cells count as occupied (the safe choice for planning).

    Returns
    -------
    grid : Grid
        Origin from the YAML (its yaw must be 0), one cell per pixel.
    occupied : ndarray of bool, shape ``grid.shape``
        Row 0 is the southern edge, as everywhere in crowdmap.
    """
    p = Path(path)
    try:
        meta = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise file_error(p, None, f"not valid YAML ({exc})".replace("\n", " ")) from None
    except OSError as exc:
        raise file_error(p, None, f"cannot read it ({exc.strerror or exc})") from None
    if not isinstance(meta, dict):
        raise file_error(p, None, "expected a mapping with image, resolution and origin")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise file_error(p, None, f"missing field {key!r}")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3):
        raise file_error(p, None, f"origin: expected [x, y, yaw], got {origin!r}")
    try:
        yaw = float(origin[2])
        occ_t = float(meta.get("occupied_thresh", 0.65))
        free_t = float(meta.get("free_thresh", 0.196))
        negate = int(meta.get("negate", 0))
        x0, y0, resolution = float(origin[0]), float(origin[1]), float(meta["resolution"])
    except (TypeError, ValueError) as exc:
        raise file_error(
            p, None, f"expected numbers in origin, resolution, thresholds and negate ({exc})"
        ) from None
    if yaw != 0.0:
        raise file_error(p, None, f"origin: a rotated map (yaw {yaw}) is not supported")
    image = p.parent / str(meta["image"])
    pixels = _read_pgm(image)
    prob = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    occupied = prob > occ_t
    if unknown_occupied:
        occupied |= prob >= free_t
    try:
        grid = Grid((x0, y0), resolution, pixels.shape)
    except InputError as exc:
        raise file_error(p, None, str(exc)) from None
    return grid, occupied[::-1].copy()


def _read_pgm(path: Path) -> NDArray[np.float64]:
    """An 8-bit binary PGM (P5) as float pixel values, top row first."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise file_error(path, None, f"cannot read the map image ({exc.strerror})") from None
    fields: list[bytes] = []
    at = 0
    while len(fields) < 4:
        while at < len(data) and data[at : at + 1].isspace():
            at += 1
        if data[at : at + 1] == b"#":
            end = data.find(b"\n", at)
            if end < 0:
                raise file_error(path, None, "truncated PGM header")
            at = end + 1
            continue
        end = at
        while end < len(data) and not data[end : end + 1].isspace():
            end += 1
        if end == at:
            raise file_error(path, None, "truncated PGM header")
        fields.append(data[at:end])
        at = end
    if fields[0] != b"P5":
        raise file_error(path, None, f"expected a binary PGM (P5), got {fields[0]!r}")
    try:
        width, height, maxval = (int(f) for f in fields[1:])
    except ValueError:
        raise file_error(path, None, "PGM header: expected integer width, height, maxval") from None
    if maxval != 255:
        raise file_error(path, None, f"expected an 8-bit PGM (maxval 255), got {maxval}")
    body = data[at + 1 :]
    if len(body) < width * height:
        raise file_error(path, None, f"expected {width * height} pixels, got {len(body)}")
    return (
        np.frombuffer(body[: width * height], dtype=np.uint8)
        .reshape(height, width)
        .astype(np.float64)
    )
