"""Recorded runs: the bird's-eye truth and the robot's readings of an episode, in one file.

A run file is a ``.npz`` (format version 1) readable with numpy alone, never pickled:

=================  ============  =========================================================
array              shape         meaning
=================  ============  =========================================================
``format_version`` ()            1
``scene``          () str        the scene as JSON (the run replays without the YAML file)
``config``         () str        the episode configuration as JSON
``seed``           ()            the episode seed
``time``           (T,)          recorded instants, s
``robot_pose``     (T, 3)        true robot pose, world frame
``odometry``       (T, 3)        the robot's odometry estimate, its own frame
``ped_id``         (K,)          pedestrian id of each recorded sample (all pedestrians)
``ped_t``          (K,)          time of the sample, s
``ped_xy``         (K, 2)        world position, m
``ped_v``          (K, 2)        world velocity, m/s
``seen_t``         (D,)          tracker detections: time, s
``seen_id``        (D,)          ... pedestrian id
``seen_xy``        (D, 2)        ... position in the robot frame at that time, m
``collision_t``    (C,)          times the robot touched something, s
``collision_kind`` (C,) str      ``pedestrian``, ``wall`` or ``obstacle``
=================  ============  =========================================================
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._files import atomic_write, npz_path, read_npz, saved_npz
from crowdmap.errors import InputError, file_error
from crowdmap.sim.episode import EpisodeConfig, Observation, Truth
from crowdmap.sim.scene import Scene
from crowdmap.tracks import Tracks

#: Version written by `RunRecorder.save` and the only one `RunFile.load` reads.
FORMAT_VERSION = 1

_ARRAYS = (
    "format_version",
    "scene",
    "config",
    "seed",
    "time",
    "robot_pose",
    "odometry",
    "ped_id",
    "ped_t",
    "ped_xy",
    "ped_v",
    "seen_t",
    "seen_id",
    "seen_xy",
    "collision_t",
    "collision_kind",
)


class RunRecorder:
    """Collects an episode's truth and readings every `every` steps.

    Parameters
    ----------
    scene, config, seed
        What produced the episode (stored in the file).
    every
        Record one step in `every` (1 = every step; 1 at dt = 0.1 s is 10 Hz).
    """

    def __init__(self, scene: Scene, config: EpisodeConfig, seed: int, every: int = 1) -> None:
        if every < 1:
            raise InputError(f"every: expected an integer >= 1, got {every}")
        self.scene, self.config, self.seed, self.every = scene, config, seed, every
        self._count = 0
        self._time: list[float] = []
        self._pose: list[NDArray[np.float64]] = []
        self._odo: list[NDArray[np.float64]] = []
        self._peds: list[tuple[NDArray, NDArray, NDArray, NDArray]] = []
        self._seen: list[tuple[NDArray, NDArray, NDArray]] = []
        self._collisions: list[tuple[float, str]] = []

    def add(self, observation: Observation, truth: Truth) -> None:
        """Record one step (collisions are kept from every step, recorded or not)."""
        self._collisions += [(truth.time, kind) for kind in truth.collisions]
        self._count += 1
        if (self._count - 1) % self.every:
            return
        t = truth.time
        self._time.append(t)
        self._pose.append(truth.robot_pose)
        self._odo.append(observation.odometry)
        self._peds.append((truth.ids, np.full(truth.ids.size, t), truth.xy, truth.velocity))
        n = observation.track_ids.size
        self._seen.append((np.full(n, t), observation.track_ids, observation.track_xy))

    def save(self, path: str | PathLike[str]) -> Path:
        """Write the run file atomically; returns its path (``.npz`` appended if missing)."""
        p = npz_path(Path(path))
        peds = _stack(self._peds, 4)
        seen = _stack(self._seen, 3)
        arrays: dict[str, ArrayLike] = {
            "format_version": np.int64(FORMAT_VERSION),
            "scene": np.str_(self.scene.model_dump_json()),
            "config": np.str_(json.dumps(self.config.as_dict())),
            "seed": np.int64(self.seed),
            "time": np.asarray(self._time, dtype=np.float64),
            "robot_pose": np.asarray(self._pose, dtype=np.float64).reshape(-1, 3),
            "odometry": np.asarray(self._odo, dtype=np.float64).reshape(-1, 3),
            "ped_id": peds[0].astype(np.int64),
            "ped_t": peds[1].astype(np.float64),
            "ped_xy": peds[2].reshape(-1, 2).astype(np.float64),
            "ped_v": peds[3].reshape(-1, 2).astype(np.float64),
            "seen_t": seen[0].astype(np.float64),
            "seen_id": seen[1].astype(np.int64),
            "seen_xy": seen[2].reshape(-1, 2).astype(np.float64),
            "collision_t": np.asarray([c[0] for c in self._collisions], dtype=np.float64),
            "collision_kind": np.asarray([c[1] for c in self._collisions], dtype=np.str_),
        }
        atomic_write(p, lambda f: np.savez_compressed(f, allow_pickle=False, **arrays))
        return p


@dataclass(frozen=True)
class RunFile:
    """A loaded run (attributes as in the module docstring's table)."""

    scene: Scene
    config: dict[str, Any]
    seed: int
    time: NDArray[np.float64]
    robot_pose: NDArray[np.float64]
    odometry: NDArray[np.float64]
    ped_id: NDArray[np.int64]
    ped_t: NDArray[np.float64]
    ped_xy: NDArray[np.float64]
    ped_v: NDArray[np.float64]
    seen_t: NDArray[np.float64]
    seen_id: NDArray[np.int64]
    seen_xy: NDArray[np.float64]
    collision_t: NDArray[np.float64]
    collision_kind: NDArray[np.str_]

    @classmethod
    def load(cls, path: str | PathLike[str]) -> RunFile:
        """Read a run file; never unpickles.

        Raises
        ------
        InputError
            Naming the file, for a missing, truncated or foreign file or another version.
        """
        p = saved_npz(Path(path))
        data = read_npz(p, _ARRAYS, FORMAT_VERSION, "crowdmap run")
        try:
            scene = Scene.model_validate_json(str(data["scene"]))
            fields: dict[str, Any] = {
                k: data[k] for k in _ARRAYS if k not in ("format_version", "scene")
            }
            fields["config"] = json.loads(str(fields["config"]))
            fields["seed"] = int(fields["seed"])
            return cls(scene=scene, **fields)
        except (ValueError, TypeError) as exc:
            raise file_error(p, None, f"inconsistent run file: {exc}") from None

    def tracks(self) -> Tracks:
        """Every pedestrian's recorded trajectory (the bird's-eye ground truth)."""
        return Tracks.from_unsorted(self.ped_id, self.ped_t, self.ped_xy, source="simulation")


def _stack(rows: Sequence[tuple[NDArray, ...]], width: int) -> list[NDArray]:
    """Concatenate per-step tuples of arrays column by column."""
    if not rows:
        return [np.empty(0)] * width
    return [np.concatenate(parts) for parts in zip(*rows, strict=True)]
