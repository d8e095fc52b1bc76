"""FlowMap: a grid whose cells hold the crowd's main flow directions.

Each cell holds up to K modes, sorted by decreasing weight. A mode is a direction (rad,
(-pi, pi]), a mean speed (m/s), a weight (its share of the cell's clustered observations;
a cell's weights sum to 1) and a count (observations clustered into it, out of the cell's
bounded sample: at most the mapper's ``max_samples_per_cell``). Absent modes are
NaN (angle, speed, weight) and 0 (count). `cell_count` is every observation that started in
the cell, including those too slow to cluster and cells too sparse to get modes.

File format (``.npz``, version 1), readable with numpy alone (``np.load(path)``):

==================  ===================  ==============================================
array               shape, dtype         meaning
==================  ===================  ==============================================
``format_version``  (), int64            1
``origin``          (2,), float64        world (x, y) of cell (0, 0)'s lower-left corner, m
``resolution``      (), float64          cell side, m
``shape``           (2,), int64          (rows, cols)
``mode_angle``      (rows, cols, K)      direction, rad, NaN where absent
``mode_speed``      (rows, cols, K)      mean speed, m/s, NaN where absent
``mode_weight``     (rows, cols, K)      weight, NaN where absent
``mode_count``      (rows, cols, K)      sampled observations in the mode (int64), 0 if absent
``cell_count``      (rows, cols), int64  observations in the cell
``meta``            (), str              JSON: parameters used, data sources
==================  ===================  ==============================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._files import atomic_write, read_npz
from crowdmap.errors import InputError, file_error
from crowdmap.grid import Grid

#: Version written by `FlowMap.save` and the only one `FlowMap.load` reads.
FORMAT_VERSION = 1

_ARRAYS = (
    "format_version",
    "origin",
    "resolution",
    "shape",
    "mode_angle",
    "mode_speed",
    "mode_weight",
    "mode_count",
    "cell_count",
    "meta",
)

# ROS map_server trinary values: 254 free, 0 occupied, 205 unknown.
_PGM_FREE, _PGM_UNKNOWN = 254, 205


@dataclass(frozen=True)
class FlowMap:
    """A crowd-flow map. See the module docstring for the meaning of each array.

    Parameters
    ----------
    grid
        The cells.
    mode_angle, mode_speed, mode_weight
        Shape (rows, cols, K), float64, NaN where a mode is absent.
    mode_count
        Shape (rows, cols, K), int64.
    cell_count
        Shape (rows, cols), int64.
    meta
        JSON-serialisable metadata (parameters, data sources, counts).
    """

    grid: Grid
    mode_angle: NDArray[np.float64]
    mode_speed: NDArray[np.float64]
    mode_weight: NDArray[np.float64]
    mode_count: NDArray[np.int64]
    cell_count: NDArray[np.int64]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        rows, cols = self.grid.shape
        angle = np.asarray(self.mode_angle, dtype=np.float64)
        if angle.ndim != 3 or angle.shape[:2] != (rows, cols):
            raise InputError(f"mode_angle: expected shape ({rows}, {cols}, K), got {angle.shape}")
        for name in ("mode_speed", "mode_weight", "mode_count"):
            if np.shape(getattr(self, name)) != angle.shape:
                raise InputError(
                    f"{name}: expected shape {angle.shape}, got {np.shape(getattr(self, name))}"
                )
        if np.shape(self.cell_count) != (rows, cols):
            raise InputError(
                f"cell_count: expected shape ({rows}, {cols}), got {np.shape(self.cell_count)}"
            )
        present = ~np.isnan(angle)
        if np.any(present & ((angle <= -np.pi) | (angle > np.pi))):
            raise InputError("mode_angle: expected radians in (-pi, pi]")
        object.__setattr__(self, "mode_angle", angle)
        object.__setattr__(self, "mode_speed", np.asarray(self.mode_speed, dtype=np.float64))
        object.__setattr__(self, "mode_weight", np.asarray(self.mode_weight, dtype=np.float64))
        object.__setattr__(self, "mode_count", np.asarray(self.mode_count, dtype=np.int64))
        object.__setattr__(self, "cell_count", np.asarray(self.cell_count, dtype=np.int64))
        json.dumps(self.meta)  # fail now, not at save time

    @property
    def max_modes(self) -> int:
        """K, the number of mode slots per cell."""
        return int(self.mode_angle.shape[2])

    @property
    def n_modes(self) -> NDArray[np.int64]:
        """Number of modes per cell, shape (rows, cols)."""
        return np.sum(~np.isnan(self.mode_angle), axis=2).astype(np.int64)

    def modes_at(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mode directions and weights of the cells containing world points.

        Parameters
        ----------
        xy
            Points, shape (N, 2), metres.

        Returns
        -------
        angle, weight : ndarray, shape (N, K)
            NaN where the cell has fewer modes or the point is off the grid.
        """
        rows, cols, inside = self.grid.cell_of(xy)
        angle = self.mode_angle[rows, cols]
        weight = self.mode_weight[rows, cols]
        angle[~inside] = np.nan
        weight[~inside] = np.nan
        return angle, weight

    # ------------------------------------------------------------------ files

    def save(self, path: str | PathLike[str]) -> Path:
        """Write the map as a version-1 ``.npz`` atomically (temp file, then rename).

        Returns
        -------
        Path
            The path written (``.npz`` is appended if missing, as numpy does).
        """
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_name(p.name + ".npz")
        arrays = {
            "format_version": np.int64(FORMAT_VERSION),
            "origin": np.asarray(self.grid.origin, dtype=np.float64),
            "resolution": np.float64(self.grid.resolution),
            "shape": np.asarray(self.grid.shape, dtype=np.int64),
            "mode_angle": self.mode_angle,
            "mode_speed": self.mode_speed,
            "mode_weight": self.mode_weight,
            "mode_count": self.mode_count,
            "cell_count": self.cell_count,
            "meta": np.str_(json.dumps(self.meta, sort_keys=True)),
        }
        atomic_write(p, lambda f: np.savez_compressed(f, **arrays))
        return p

    @classmethod
    def load(cls, path: str | PathLike[str]) -> FlowMap:
        """Read a map written by `save`; never unpickles.

        Raises
        ------
        InputError
            Naming the file, for a missing, truncated, corrupted or non-npz file, another
            format version, a missing array or inconsistent shapes.
        """
        p = Path(path)
        try:
            data = read_npz(p, _ARRAYS, FORMAT_VERSION, "crowdmap flow map")
            grid = Grid(tuple(data["origin"]), float(data["resolution"]), tuple(data["shape"]))
            return cls(
                grid,
                data["mode_angle"],
                data["mode_speed"],
                data["mode_weight"],
                data["mode_count"],
                data["cell_count"],
                json.loads(str(data["meta"])),
            )
        except InputError as exc:
            message = str(exc)
            if message.startswith(str(p)):
                raise
            raise file_error(p, None, f"inconsistent flow map: {message}") from None
        except (ValueError, TypeError, KeyError) as exc:
            raise file_error(p, None, f"inconsistent flow map: {exc}") from None

    def to_ros_map(self, path: str | PathLike[str]) -> tuple[Path, Path]:
        """Export traversability for ROS ``map_server``: a PGM image and its YAML.

        Cells where pedestrians were observed (``cell_count > 0``) are free (254), all
        others unknown (205); nothing is marked occupied, since walking people say where
        one can go, not where walls are. The image's top row is the grid's last (northern)
        row, as map_server expects.

        Parameters
        ----------
        path
            The ``.pgm`` path; the ``.yaml`` is written beside it with the same stem.

        Returns
        -------
        (Path, Path)
            The PGM and YAML paths.
        """
        pgm = Path(path).with_suffix(".pgm")
        yaml = pgm.with_suffix(".yaml")
        rows, cols = self.grid.shape
        img = np.where(self.cell_count > 0, _PGM_FREE, _PGM_UNKNOWN).astype(np.uint8)[::-1]
        header = f"P5\n# crowdmap traversability\n{cols} {rows}\n255\n".encode("ascii")
        atomic_write(pgm, lambda f: f.write(header + img.tobytes()))
        x0, y0 = self.grid.origin
        text = (
            f"image: {pgm.name}\n"
            f"mode: trinary\n"
            f"resolution: {self.grid.resolution!r}\n"
            f"origin: [{x0!r}, {y0!r}, 0.0]\n"
            f"negate: 0\n"
            f"occupied_thresh: 0.65\n"
            f"free_thresh: 0.196\n"
        )
        atomic_write(yaml, lambda f: f.write(text.encode("utf-8")))
        return pgm, yaml
