"""Option types and helpers shared by the ``crowdmap`` commands."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from tqdm import tqdm

from crowdmap.errors import InputError
from crowdmap.experiments import BORROW_NEIGHBOURS, MAPPING_PLANNERS
from crowdmap.sim.scene import Scene, load_scene

SceneArg = Annotated[
    str | None,
    typer.Argument(
        metavar="NAME", help="A built-in scene (see `crowdmap scenes`).", show_default=False
    ),
]

SceneFileOpt = Annotated[
    Path | None,
    typer.Option(
        "--scene-file", help="A scene YAML file instead of a built-in NAME.", show_default=False
    ),
]

SeedOpt = Annotated[int, typer.Option("--seed", min=0, help="Seed of every random choice.")]
ResolutionOpt = Annotated[float, typer.Option("--resolution", help="Cell side, m.")]
JsonOpt = Annotated[bool, typer.Option("--json", metavar="", help="Print the result as JSON.")]
MappingPlannersOpt = Annotated[
    str,
    typer.Option(
        "--mapping-planners",
        help="Comma-separated planners whose loops through the tasks the navigation map's "
        "mapping run drives (see NavigationConfig.mapping_planners).",
    ),
]
#: `MappingPlannersOpt`'s default: the navigation experiment's.
DEFAULT_MAPPING_PLANNERS = ",".join(MAPPING_PLANNERS)

BorrowNeighboursOpt = Annotated[
    bool,
    typer.Option(
        "--borrow-neighbours/--maps-as-mapped",
        metavar="",
        help="Navigate on the navigation maps with every cell without modes given its "
        "busiest neighbour's (NavigationConfig.borrow_neighbours), or on the maps as mapped.",
    ),
]
#: `BorrowNeighboursOpt`'s default: the navigation experiment's.
DEFAULT_BORROW_NEIGHBOURS = BORROW_NEIGHBOURS

MappingDurationOpt = Annotated[
    float, typer.Option("--mapping-duration", min=10.0, help="Mapping run first, s.")
]


def scene_from(name: str | None, scene_file: Path | None) -> Scene:
    """The scene named by a command's NAME argument or its --scene-file (exactly one)."""
    if name is not None and scene_file is None:
        return load_scene(name)
    if name is None and scene_file is not None:
        if not scene_file.is_file():
            raise InputError(f"--scene-file: {scene_file}: no such file")
        return load_scene(scene_file)
    raise InputError("give a scene NAME or --scene-file PATH (one of them)")


def sim_progress(total: float, desc: str) -> tqdm:
    """A progress bar in simulated seconds (hidden when not on a terminal)."""
    return tqdm(total=round(total), desc=desc, unit="sim s", disable=None, leave=False)


def strict_json(value: object) -> object:
    """`value` with NaN and infinities as None, so that the JSON is strict."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def parse_point(text: str, name: str) -> np.ndarray:
    """``"X,Y"`` as a (2,) array of finite metres, or an `InputError` naming option `name`."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        point = np.array([float(parts[0]), float(parts[1])])
    except ValueError:
        raise InputError(f"{name}: expected X,Y in metres (e.g. 4,25), got {text!r}") from None
    if not np.all(np.isfinite(point)):
        raise InputError(f"{name}: expected finite X,Y in metres, got {text!r}")
    return point


def parse_pose(text: str, name: str) -> np.ndarray:
    """``"X,Y,YAW"`` as a (3,) array (m, m, rad), or an `InputError` naming option `name`."""
    parts = text.split(",")
    try:
        if len(parts) != 3:
            raise ValueError
        pose = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(
            f"{name}: expected X,Y,YAW in m, m, rad (e.g. 4,25,1.57), got {text!r}"
        ) from None
    if not np.all(np.isfinite(pose)):
        raise InputError(f"{name}: expected finite X,Y,YAW, got {text!r}")
    return pose


def parse_names(text: str, allowed: tuple[str, ...], name: str) -> tuple[str, ...]:
    """A comma-separated list of distinct names from `allowed`, or an `InputError`
    naming option `name`."""
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in items if t not in allowed]
    if bad or not items or len(set(items)) != len(items):
        raise InputError(
            f"{name}: expected a comma-separated list of distinct names from "
            f"{', '.join(allowed)}, got {text!r}"
        )
    return items
