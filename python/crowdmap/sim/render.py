"""Figures of scenes (geometry, routes, sources and sinks, robot starts and tasks) and
animations of recorded runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from matplotlib.patches import Polygon as PolygonPatch

from crowdmap._files import atomic_path, check_writable
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap
from crowdmap.mapper import CrowdMapper
from crowdmap.observations import LocalObservations, robot_to_world_observations
from crowdmap.sim.run import RunFile
from crowdmap.sim.scene import FlowRoute, LoopRoute, Scene

_GROUP_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")


def plot_scene(scene: Scene, title: str | None = None, routes: bool = True) -> Figure:
    """Draw a scene: obstacles (grey), walls (black) and, with `routes`, each group's route
    (coloured arrows along loops, dashed paths from sources to sinks) and the robot's
    starts and goals."""
    x0, y0, x1, y1 = scene.bounds
    arrow = 0.04 * max(x1 - x0, y1 - y0)  # direction arrows, metres
    width = 14.0 if (x1 - x0) > 2 * (y1 - y0) else 10.0
    height = float(np.clip(width * 0.75 * (y1 - y0) / (x1 - x0) + 1.0, 3.5, 12.0))
    fig = Figure(figsize=(width, height), layout="constrained")
    ax = fig.add_subplot()
    for o in scene.obstacles:
        ax.add_patch(PolygonPatch(np.asarray(o.shape.exterior.coords), color="0.6", zorder=1))
    for wall in scene.walls:
        xy = np.asarray(wall)
        ax.plot(xy[:, 0], xy[:, 1], color="black", lw=2, zorder=2)
    for i, group in enumerate(scene.pedestrians if routes else []):
        colour = _GROUP_COLOURS[i % len(_GROUP_COLOURS)]
        label = f"{group.name} ({scene.group_size(group)})"
        route = group.route
        if isinstance(route, LoopRoute):
            pts = np.asarray([*route.loop, route.loop[0]])
            ax.plot(pts[:, 0], pts[:, 1], color=colour, lw=1.5, label=label, zorder=3)
            mid = (pts[:-1] + pts[1:]) / 2
            d = pts[1:] - pts[:-1]
            d = d / np.linalg.norm(d, axis=1, keepdims=True) * arrow
            ax.quiver(
                mid[:, 0],
                mid[:, 1],
                d[:, 0],
                d[:, 1],
                color=colour,
                angles="xy",
                scale_units="xy",
                scale=1,
                pivot="mid",
                width=0.004,
                zorder=3,
            )
        elif isinstance(route, FlowRoute):
            for j, (src, snk) in enumerate(route.journeys()):
                pts = np.asarray([src.center, *route.via, snk.center])
                ax.plot(
                    pts[:, 0],
                    pts[:, 1],
                    color=colour,
                    lw=1.2,
                    ls="--",
                    zorder=3,
                    label=label if j == 0 else None,
                )
                ax.annotate(
                    "", pts[-1], pts[-2], zorder=3, arrowprops={"arrowstyle": "->", "color": colour}
                )
            for reg, hatch in [(r, "//") for r in route.sources] + [(r, "..") for r in route.sinks]:
                (cx, cy), (w, h) = reg.center, reg.size
                ax.add_patch(
                    Rectangle(
                        (cx - w / 2, cy - h / 2),
                        w,
                        h,
                        fill=False,
                        edgecolor=colour,
                        hatch=hatch,
                        zorder=3,
                    )
                )
    starts = np.asarray(scene.robot.starts if routes else np.empty((0, 3)))
    ax.quiver(
        starts[:, 0],
        starts[:, 1],
        arrow * np.cos(starts[:, 2]),
        arrow * np.sin(starts[:, 2]),
        color="red",
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.006,
        zorder=4,
        label="robot starts",
    )
    for task in scene.robot.tasks if routes else []:
        ax.plot(*task.goal, marker="*", color="red", ms=12, zorder=4)
        ax.plot(
            [task.start[0], task.goal[0]],
            [task.start[1], task.goal[1]],
            color="red",
            lw=0.6,
            ls=":",
            zorder=4,
        )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if routes:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(
        title
        or f"{scene.name}: {x1 - x0:g} x {y1 - y0:g} m, {scene.n_pedestrians} pedestrians "
        f"({scene.density:.3f} per m²); hatched: sources //, sinks .."
    )
    return fig


def check_animation_path(path: Path, option: str = "animation") -> Path:
    """`path` if it names a .gif or .mp4 (with ffmpeg on the PATH) that may be written
    there, else an InputError naming `option`."""
    import shutil

    check_writable(path, option)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InputError(f"{option} {path}: expected a .gif or .mp4 animation file")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise InputError(f"{option} {path}: .mp4 needs ffmpeg on the PATH; write a .gif instead")
    return path


def animate_run(
    run: RunFile, path: Path, every: float = 0.5, fps: int = 10, show_map: bool = True
) -> Path:
    """Write an animation of a recorded run: pedestrians, the robot, its perception range
    and, with `show_map`, the crowd-flow map the robot builds from what it has seen so far
    (its tracker's detections, placed with its true pose, fused by a default `CrowdMapper`).

    Parameters
    ----------
    run
        A loaded run file.
    path
        ``.gif`` (Pillow) or ``.mp4`` (needs ffmpeg on the PATH).
    every
        Simulated seconds between frames.
    fps
        Frames per second of the animation (so it plays at ``every * fps`` x real time).
    show_map
        Draw the robot's map as it grows (arrows: mode directions, length: weight).
    """
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    check_animation_path(path)
    scene = run.scene
    fig = plot_scene(scene, title=f"{scene.name} (seed {run.seed})", routes=False)
    ax = fig.axes[0]
    people = ax.scatter([], [], s=12, color="tab:blue", zorder=5)
    robot = ax.scatter([], [], s=40, color="red", zorder=6)
    perception = Circle(
        (0, 0), run.config["sensors"]["perception_range"], fill=False, color="red", lw=0.8, zorder=6
    )
    ax.add_patch(perception)
    label = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", zorder=7)
    frame_times = np.arange(run.time[0], run.time[-1] + 1e-9, every)
    index = np.searchsorted(run.time, frame_times - 1e-9)
    order = np.argsort(run.ped_t, kind="stable")
    bounds = np.searchsorted(run.ped_t[order], run.time - 1e-9)
    bounds = np.r_[bounds, order.size]
    builder = _MapReplay(run) if show_map else None
    arrows: list = []

    def draw(f: int) -> tuple:
        k = int(index[f])
        if builder is not None:
            flow_map = builder.until(k)
            for artist in arrows:
                artist.remove()
            arrows.clear()
            if flow_map is not None:
                arrows.append(_quiver(ax, flow_map))
        members = order[bounds[k] : bounds[k + 1]]
        people.set_offsets(run.ped_xy[members])
        pose = run.robot_pose[k]
        robot.set_offsets(pose[None, :2])
        perception.center = (pose[0], pose[1])
        label.set_text(f"t = {run.time[k]:.1f} s")
        return people, robot, perception, label

    animation = FuncAnimation(fig, draw, frames=len(frame_times), blit=False)
    writer = PillowWriter(fps=fps) if path.suffix.lower() == ".gif" else FFMpegWriter(fps=fps)
    with atomic_path(path) as partial:  # a failed encoding leaves no half-written file
        animation.save(partial, writer=writer, dpi=80)
    return path


class _MapReplay:
    """Rebuild the robot's online map from a run's recorded detections, step by step."""

    def __init__(self, run: RunFile) -> None:
        self.run = run
        self.local = LocalObservations()
        self.mapper = CrowdMapper(extent=run.scene.bounds)
        self.done = 0
        order = np.argsort(run.seen_t, kind="stable")
        self.order = order
        self.bounds = np.r_[np.searchsorted(run.seen_t[order], run.time - 1e-9), order.size]

    def until(self, k: int) -> FlowMap | None:
        """The map after the recorded steps up to index `k` (None while still empty)."""
        run = self.run
        new = []
        for j in range(self.done, k + 1):
            rows = self.order[self.bounds[j] : self.bounds[j + 1]]
            starts, obs = self.local.add(
                run.time[j], run.seen_id[rows], run.seen_xy[rows], run.odometry[j]
            )
            if obs.size:
                at = run.robot_pose[np.searchsorted(run.time, starts - 1e-9)]
                new.append(robot_to_world_observations(obs, at))
        self.done = k + 1
        if new:
            self.mapper.partial_fit(np.concatenate(new))
        if not self.mapper.n_observations_ or self.mapper.n_observations_ == self.mapper.n_outside_:
            return None
        return self.mapper.flow_map()


def _quiver(ax: Axes, flow_map: FlowMap):
    """Arrows for a map's modes (length = weight), drawn under the people."""
    present = ~np.isnan(flow_map.mode_angle)
    centers = np.broadcast_to(flow_map.grid.cell_centers()[:, :, None, :], (*present.shape, 2))[
        present
    ]
    length = flow_map.mode_weight[present] * 0.9 * flow_map.grid.resolution
    angle = flow_map.mode_angle[present]
    return ax.quiver(
        centers[:, 0],
        centers[:, 1],
        length * np.cos(angle),
        length * np.sin(angle),
        color="tab:green",
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.003,
        zorder=4,
    )
