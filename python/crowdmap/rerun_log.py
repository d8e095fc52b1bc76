"""Runs as rerun recordings (``.rrd``) that a person can scrub through in the rerun viewer.

`RerunLog` writes one recording with one timeline, ``sim_time`` (seconds): the scene's
walls and obstacles and a flow map (static), and per step the pedestrians, the robot's
true pose and, when given, its estimated pose, the particle cloud and the planned path.
Entity paths are under ``world/`` (world frame, metres)::

    world/walls, world/obstacles        static line strips
    world/flow                          static arrows: each cell's strongest mode, m/s
    world/people                        points
    world/robot/true, world/robot/estimate   a point and a 0.5 m heading arrow each
    world/robot/particles               points
    world/robot/path                    a line strip

Several runs in one recording (`step`'s ``run``) put their people and robot under
``world/runs/<run>/`` instead; ``crowdmap experiment navigation --rerun OUT.rrd`` logs the
first run of every localizer/planner pair so (they share a task and a crowd seed).

`log_run` replays a simulator run file (``crowdmap simulate ... --rerun OUT.rrd``). Open
the file with ``rerun OUT.rrd``. rerun-sdk is an optional dependency (the ``rerun`` extra).
"""

from __future__ import annotations

import math
import os
from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from crowdmap._extras import require
from crowdmap._files import check_writable
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap
from crowdmap.sim.run import RunFile
from crowdmap.sim.scene import Scene

#: The timeline every step is logged on.
TIMELINE = "sim_time"


def check_recording_path(path: Path, option: str = "recording") -> Path:
    """`path` if a ``.rrd`` file may be written there (before any work starts), else an
    InputError naming `option`."""
    require("rerun", "rerun")
    check_writable(path, option)
    if path.suffix.lower() != ".rrd":
        raise InputError(f"{option} {path}: expected a .rrd file name")
    return path


class RerunLog:
    """A rerun recording of one run (see the module docstring).

    Parameters
    ----------
    path
        The ``.rrd`` file to write.
    scene
        Its walls and obstacles are logged once, static.
    application
        rerun's application id.
    """

    def __init__(
        self, path: str | PathLike[str], scene: Scene, application: str = "crowdmap"
    ) -> None:
        rr = require("rerun", "rerun")

        self._rr = rr
        self.path = check_recording_path(Path(path), "path")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # written beside under another name, renamed when closed: a run that fails or is
        # interrupted leaves no half-written recording (see `abort`)
        self._partial = self.path.with_name(f".{self.path.name}.partial")
        self._rec = rr.RecordingStream(application)
        self._rec.save(self._partial)
        walls = [np.asarray(w, dtype=np.float32) for w in scene.walls]
        if walls:
            self._rec.log("world/walls", rr.LineStrips2D(walls, colors=[90, 90, 90]), static=True)
        shapes = [np.asarray(o.shape.exterior.coords, dtype=np.float32) for o in scene.obstacles]
        if shapes:
            self._rec.log(
                "world/obstacles", rr.LineStrips2D(shapes, colors=[140, 110, 80]), static=True
            )

    def flow_map(self, flow_map: FlowMap) -> None:
        """Log `flow_map`'s strongest mode per cell as static arrows (m/s) at cell centres."""
        rr = self._rr
        has = flow_map.n_modes > 0
        centres = flow_map.grid.cell_centers()[has]
        angle = flow_map.mode_angle[has][:, 0]
        speed = np.nan_to_num(flow_map.mode_speed[has][:, 0], nan=1.0)
        vectors = np.column_stack((speed * np.cos(angle), speed * np.sin(angle)))
        self._rec.log("world/flow", rr.Arrows2D(origins=centres, vectors=vectors), static=True)

    def step(
        self,
        time: float,
        people: ArrayLike,
        robot_pose: ArrayLike,
        estimate: ArrayLike | None = None,
        particles: ArrayLike | None = None,
        path: ArrayLike | None = None,
        run: str | None = None,
    ) -> None:
        """Log one step at `time` s.

        Parameters
        ----------
        time
            Simulated time, s.
        people
            Shape (N, 2): the pedestrians, world frame, m.
        robot_pose, estimate
            Shape (3,): the true and the estimated pose (x, y, theta).
        particles
            Shape (P, 3) or (P, 2): the filter's particles.
        path
            Shape (K, 2): the planned path.
        run
            Several runs in one recording (the same scene, each on the timeline from 0):
            this run's people and robot go under ``world/runs/<run>/`` instead of
            ``world/``.
        """
        rr = self._rr
        rec = self._rec
        base = "world" if run is None else f"world/runs/{run}"
        rec.set_time(TIMELINE, duration=float(time))
        crowd = np.asarray(people, dtype=np.float64).reshape(-1, 2)  # (0, 2): nobody around
        rec.log(f"{base}/people", rr.Points2D(crowd, radii=0.25))
        self._pose(f"{base}/robot/true", robot_pose, [220, 40, 40])
        if estimate is not None:
            self._pose(f"{base}/robot/estimate", estimate, [40, 90, 220])
        if particles is not None:
            cloud = np.asarray(particles)[:, :2]
            rec.log(f"{base}/robot/particles", rr.Points2D(cloud, radii=0.03, colors=[40, 90, 220]))
        if path is not None:
            rec.log(f"{base}/robot/path", rr.LineStrips2D([np.asarray(path)[:, :2]]))

    def estimate(
        self,
        time: float,
        name: str,
        pose: ArrayLike,
        particles: ArrayLike | None = None,
        run: str | None = None,
    ) -> None:
        """Log one more estimated pose at `time` s, as ``robot/<name>`` (with its
        particles as ``robot/<name>/particles``), for runs with several localizers."""
        rr = self._rr
        rec = self._rec
        base = "world" if run is None else f"world/runs/{run}"
        rec.set_time(TIMELINE, duration=float(time))
        self._pose(f"{base}/robot/{name}", pose, [40, 90, 220])
        if particles is not None:
            cloud = np.asarray(particles)[:, :2]
            rec.log(f"{base}/robot/{name}/particles", rr.Points2D(cloud, radii=0.03))

    def _pose(self, entity: str, pose: ArrayLike, colour: list[int]) -> None:
        """A pose (x, y, theta) as a point at `entity` and a 0.5 m arrow at its heading."""
        rr = self._rr
        x, y, theta = (float(v) for v in np.asarray(pose)[:3])
        self._rec.log(entity, rr.Points2D([[x, y]], radii=0.2, colors=[colour]))
        heading = [[0.5 * math.cos(theta), 0.5 * math.sin(theta)]]
        self._rec.log(
            f"{entity}/heading", rr.Arrows2D(origins=[[x, y]], vectors=heading, colors=[colour])
        )

    def close(self) -> None:
        """Write everything out and close the file (with its footer) under its name."""
        self._rec.flush()
        self._rec.disconnect()
        os.replace(self._partial, self.path)

    def abort(self) -> None:
        """Stop recording and remove what was written."""
        self._rec.disconnect()
        self._partial.unlink(missing_ok=True)

    def __enter__(self) -> RerunLog:
        return self

    def __exit__(self, kind: type[BaseException] | None, *rest: object) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def log_run(run: RunFile, path: str | PathLike[str], every: float = 0.1) -> Path:
    """Write a simulator run file as a rerun recording: the pedestrians and the robot
    every `every` s.

    Returns
    -------
    Path
        The ``.rrd`` file.
    """
    order = np.argsort(run.ped_t, kind="stable")
    bounds = np.r_[np.searchsorted(run.ped_t[order], run.time - 1e-9), order.size]
    times = np.arange(run.time[0], run.time[-1] + 1e-9, every)
    index = np.searchsorted(run.time, times - 1e-9)
    with RerunLog(path, run.scene) as log:
        for k in index.tolist():
            members = order[bounds[k] : bounds[k + 1]]
            log.step(float(run.time[k]), run.ped_xy[members], run.robot_pose[k])
    return log.path


def summary(path: str | PathLike[str]) -> dict[str, int]:
    """Rows per entity path of an ``.rrd`` file, read back with rerun's own reader."""
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file (expected a rerun recording, .rrd)")
    out: dict[str, int] = {}
    for chunk in RrdReader(p).stream():
        entity = str(chunk.entity_path)
        out[entity] = out.get(entity, 0) + int(chunk.num_rows)
    return out


__all__ = ["TIMELINE", "RerunLog", "check_recording_path", "log_run", "summary"]
