"""A tree of coordinate frames over time, as ROS's tf2 keeps it, for placing recorded people.

Each frame has at most one parent; an edge holds the child's pose in its parent frame,
either static (one value, valid at every time) or a time series, interpolated between its
samples (translation linearly, rotation by spherical linear interpolation) and never
extrapolated, as tf2 refuses to. `TransformTree.lookup` composes the edges from one frame
up to the frames' common ancestor and down to the other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

#: How far (s) a lookup may fall outside a moving edge's samples: clock rounding only.
TIME_TOLERANCE = 1e-6


class TransformError(LookupError):
    """A transform the tree cannot give: no chain of frames, or a time outside an edge."""


@dataclass
class _Edge:
    parent: str
    static: bool
    time: list[float] = field(default_factory=list)
    translation: list[NDArray[np.float64]] = field(default_factory=list)
    rotation: list[NDArray[np.float64]] = field(default_factory=list)
    _ready: tuple[NDArray[np.float64], NDArray[np.float64], Slerp | Rotation] | None = None

    def at(self, child: str, t: float) -> tuple[Rotation, NDArray[np.float64]]:
        """The child's rotation and translation in the parent frame at time `t`."""
        if self.static:
            return Rotation.from_quat(self.rotation[-1]), self.translation[-1]
        if self._ready is None:
            order = np.argsort(self.time, kind="stable")
            times = np.asarray(self.time)[order]
            keep = np.concatenate(([True], np.diff(times) > 0))  # a repeated stamp: the first
            times = times[keep]
            xyz = np.asarray(self.translation)[order][keep]
            quats = np.asarray(self.rotation)[order][keep]
            rotations = Rotation.from_quat(quats)
            slerp = Slerp(times, rotations) if len(times) > 1 else rotations[0]
            self._ready = (times, xyz, slerp)
        times, xyz, slerp = self._ready
        if not times[0] - TIME_TOLERANCE <= t <= times[-1] + TIME_TOLERANCE:
            raise TransformError(
                f"{self.parent!r} -> {child!r} at {t:g} s, outside its transforms "
                f"({times[0]:g} to {times[-1]:g} s)"
            )
        t = min(max(t, times[0]), times[-1])
        if isinstance(slerp, Rotation):  # one sample: it holds at its own time only
            return slerp, xyz[0]
        moved = np.array([np.interp(t, times, xyz[:, k]) for k in range(3)])
        return slerp([t])[0], moved


class TransformTree:
    """Frames and the transforms between them (see the module docstring)."""

    def __init__(self) -> None:
        self._edges: dict[str, _Edge] = {}

    def add(
        self,
        parent: str,
        child: str,
        time: float,
        translation: ArrayLike,
        rotation: ArrayLike,
        static: bool = False,
    ) -> None:
        """Add the pose of `child` in `parent` at `time` s.

        Parameters
        ----------
        translation : (3,)
            The child's origin in the parent frame, m.
        rotation : (4,)
            Its orientation as a quaternion (x, y, z, w), as in ``geometry_msgs``.
        static
            The transform holds at every time (``/tf_static``); a later static value
            replaces an earlier one.

        Raises
        ------
        TransformError
            If `child` already has another parent, or would be its own ancestor, or one
            edge mixes static and moving transforms.
        """
        q = np.asarray(rotation, dtype=np.float64).reshape(4)
        if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
            raise TransformError(f"{parent!r} -> {child!r} at {time:g} s: invalid rotation {q}")
        edge = self._edges.get(child)
        if edge is None:
            if child in self._root_of(parent):
                raise TransformError(f"frame {child!r} would be its own ancestor via {parent!r}")
            edge = self._edges[child] = _Edge(parent, static)
        elif edge.parent != parent:
            raise TransformError(f"frame {child!r} has two parents, {edge.parent!r} and {parent!r}")
        elif edge.static != static:
            raise TransformError(f"{parent!r} -> {child!r} is both static and moving")
        if static:
            edge.time, edge.translation, edge.rotation = [], [], []
        edge.time.append(float(time))
        edge.translation.append(np.asarray(translation, dtype=np.float64).reshape(3))
        edge.rotation.append(q / np.linalg.norm(q))
        edge._ready = None

    def has(self, child: str) -> bool:
        """Whether `child` has a parent in the tree."""
        return child in self._edges

    @property
    def frames(self) -> list[str]:
        """Every frame named in the tree, sorted."""
        return sorted(set(self._edges) | {e.parent for e in self._edges.values()})

    def root(self, frame: str) -> str:
        """The topmost ancestor of `frame` (`frame` itself if it has no parent)."""
        return self._root_of(frame)[-1]

    def _root_of(self, frame: str) -> list[str]:
        """`frame` and its ancestors, nearest first."""
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]].parent)
        return chain

    def _to_ancestor(self, chain: list[str], t: float) -> tuple[Rotation, NDArray[np.float64]]:
        """The pose of ``chain[0]`` in ``chain[-1]`` (each a child of the next)."""
        rot, pos = Rotation.identity(), np.zeros(3)
        for child in chain[:-1]:
            r, p = self._edges[child].at(child, t)
            rot, pos = r * rot, r.apply(pos) + p
        return rot, pos

    def lookup(self, target: str, source: str, t: float) -> tuple[Rotation, NDArray[np.float64]]:
        """The transform that takes points in `source` to `target` at time `t` s.

        Returns
        -------
        (Rotation, (3,) m)
            ``target_point = rotation.apply(source_point) + translation``.

        Raises
        ------
        TransformError
            If the two frames are not connected, or `t` is outside a moving edge's span.
        """
        up, down = self._root_of(source), self._root_of(target)
        common = next((f for f in up if f in down), None)
        if common is None:
            raise TransformError(f"no transform from {source!r} to {target!r}")
        r_s, p_s = self._to_ancestor(up[: up.index(common) + 1], t)
        r_t, p_t = self._to_ancestor(down[: down.index(common) + 1], t)
        inv = r_t.inv()
        return inv * r_s, inv.apply(p_s - p_t)

    def transform(
        self, target: str, source: str, t: float, points: ArrayLike
    ) -> NDArray[np.float64]:
        """`points` (N, 3) m in `source` at time `t`, in `target` (see `lookup`)."""
        rot, pos = self.lookup(target, source, t)
        return np.asarray(rot.apply(np.asarray(points, dtype=np.float64).reshape(-1, 3)) + pos)


__all__ = ["TIME_TOLERANCE", "TransformError", "TransformTree"]
