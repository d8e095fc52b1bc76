"""crowdmap: robots that navigate crowds by treating the people around them as a sensor.

The pipeline: pedestrian `Tracks` -> observations ``(N, 4)`` [x, y, l, theta]
(`observations_from_tracks`) -> `CrowdMapper` -> `FlowMap` (saved, plotted, scored with
`crowdmap.metrics`).
"""

from importlib.metadata import version as _version

from crowdmap.errors import InputError, SimulationError
from crowdmap.flowmap import FlowMap
from crowdmap.grid import Grid
from crowdmap.mapper import CrowdMapper
from crowdmap.observations import local_view, observations_from_tracks
from crowdmap.tracks import Tracks

__version__ = _version("crowdmap")  # the package metadata, from Cargo.toml

__all__ = [
    "CrowdMapper",
    "FlowMap",
    "Grid",
    "InputError",
    "SimulationError",
    "Tracks",
    "__version__",
    "local_view",
    "observations_from_tracks",
]
