"""Figures of scenes: geometry, routes, sources and sinks, robot starts and tasks."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.patches import Rectangle

from crowdmap.sim.scene import FlowRoute, LoopRoute, Scene

_GROUP_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")


def plot_scene(scene: Scene, title: str | None = None) -> Figure:
    """Draw a scene: obstacles (grey), walls (black), each group's route (coloured arrows
    along loops, dashed paths from sources to sinks), and the robot's starts and goals."""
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
    for i, group in enumerate(scene.pedestrians):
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
    starts = np.asarray(scene.robot.starts)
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
    for task in scene.robot.tasks:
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
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(
        title
        or f"{scene.name}: {x1 - x0:g} x {y1 - y0:g} m, {scene.n_pedestrians} pedestrians "
        f"({scene.density:.3f} per m²); hatched: sources //, sinks .."
    )
    return fig
