"""``crowdmap plan``: a path on a flow map and a static layer."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from crowdmap._files import save_figure
from crowdmap.cli._common import JsonOpt, parse_point, scene_from
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap
from crowdmap.planning.costmap import HEURISTICS, Costmap
from crowdmap.planning.planners import PLANNERS, Plan

# Choices as enums, which is how typer shows and checks them (see cli.recordings).
Planner = Enum("Planner", {p: p for p in PLANNERS}, type=str)  # type: ignore[misc]
Heuristic = Enum("Heuristic", {h: h for h in HEURISTICS}, type=str)  # type: ignore[misc]
PlannerOpt = Annotated[Planner, typer.Option("--planner", help="The planner.")]


def plan_command(
    map_path: Annotated[Path, typer.Option("--map", help="Flow map (.npz) for the flow layer.")],
    start: Annotated[str, typer.Option("--start", help="Start X,Y (m).")],
    goal: Annotated[str, typer.Option("--goal", help="Goal X,Y (m).")],
    scene: Annotated[
        str | None,
        typer.Option("--scene", help="Static layer from a built-in scene.", show_default=False),
    ] = None,
    scene_file: Annotated[
        Path | None,
        typer.Option("--scene-file", help="Static layer from a scene YAML.", show_default=False),
    ] = None,
    ros_map: Annotated[
        Path | None,
        typer.Option("--ros-map", help="Static layer from a map_server YAML.", show_default=False),
    ] = None,
    planner_choice: PlannerOpt = Planner["crowdplanner"],
    resolution: Annotated[
        float, typer.Option("--resolution", min=0.01, help="Planning cell, m.")
    ] = 0.5,
    inflation: Annotated[
        float | None,
        typer.Option(
            "--inflation",
            min=0.0,
            help="Blocking radius around geometry, m (default: the robot radius + 0.1).",
            show_default=False,
        ),
    ] = None,
    snap: Annotated[
        bool,
        typer.Option(
            "--snap", metavar="", help="Move a blocked start/goal to the nearest free cell."
        ),
    ] = False,
    heuristic: Annotated[
        Heuristic,
        typer.Option("--heuristic", help="admissible (c_min x octile distance) or paper (octile)."),
    ] = Heuristic["admissible"],
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot", help="Also draw the path on the map (PNG/SVG/PDF).", show_default=False
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Plan a path on a flow map and a static layer; print it (world m), its cost and length.

    Without --scene, --scene-file or --ros-map the flow map alone says where one can go
    (the paper's flow-only mode: cells where nobody was seen are blocked).
    """
    from crowdmap.grid import Grid

    planner = str(planner_choice.value)
    from crowdmap.planning import CostParams, make_planner, read_ros_map

    if sum(x is not None for x in (scene, scene_file, ros_map)) > 1:
        raise InputError("give at most one of --scene, --scene-file and --ros-map")
    if plot is not None:
        from crowdmap.plotting import check_figure_path

        check_figure_path(plot, "--plot")
    flow_map = FlowMap.load(map_path)
    s, g = parse_point(start, "--start"), parse_point(goal, "--goal")
    radius = 0.2
    occupancy = None
    extent = flow_map.grid.extent
    if scene is not None or scene_file is not None:
        from crowdmap.sim.occupancy import occupancy_grid

        sc = scene_from(scene, scene_file)  # exactly one of them, checked above
        occupancy, radius, extent = occupancy_grid(sc), sc.robot.radius, sc.bounds
    elif ros_map is not None:
        occupancy = read_ros_map(ros_map)
        extent = occupancy[0].extent
    params = CostParams(
        heuristic=heuristic.value, unobserved_penalty=np.inf if occupancy is None else 1.0
    )
    grid = Grid.from_extent(extent, resolution)
    costmap = Costmap.build(
        grid,
        occupancy,
        flow_map,
        inflation=radius + 0.1 if inflation is None else inflation,
        params=params,
    )
    if occupancy is not None and not costmap.observed.any():
        x0, y0, x1, y1 = flow_map.grid.extent
        typer.echo(
            f"note: {map_path} (x {x0:g}..{x1:g} m, y {y0:g}..{y1:g} m) has no cells "
            "with people on the planning grid: the path follows distance alone",
            err=True,
        )
    result = make_planner(planner, costmap, snap=snap).plan(s, g)
    if plot is not None:
        _plot_plan(costmap, flow_map, result, plot, planner)
    if as_json:
        typer.echo(json.dumps({"planner": planner, **result.as_dict()}))
        if not result.found:
            raise typer.Exit(1)
        return
    for note in result.snapped:
        typer.echo(note)
    if not result.found:
        typer.echo(f"{planner}: no path from {start} to {goal}")
        raise typer.Exit(1)
    typer.echo(
        f"{planner}: {len(result.xy)} waypoints, length {result.length:.2f} m, "
        f"cost {result.cost:.2f}"
    )
    for x, y in result.xy:
        typer.echo(f"{x:.3f},{y:.3f}")


def _plot_plan(costmap: Costmap, flow_map: FlowMap, plan: Plan, path: Path, planner: str) -> None:
    """The flow map, the blocked cells (brown) and the path, saved to `path`."""
    from matplotlib.colors import ListedColormap

    from crowdmap.plotting import check_figure_path, plot_flow_map

    check_figure_path(path)
    fig = plot_flow_map(flow_map)
    ax = fig.axes[0]
    x0, y0, x1, y1 = costmap.grid.extent
    blocked = np.ma.masked_where(~costmap.blocked, costmap.blocked)
    brown = ListedColormap(["#8c564b"])
    ax.imshow(blocked, origin="lower", extent=(x0, x1, y0, y1), cmap=brown, alpha=0.55)
    ax.set_title(f"{planner}: length {plan.length:.1f} m (brown: blocked)")
    if plan.found:
        ax.plot(plan.xy[:, 0], plan.xy[:, 1], color="tab:red", lw=2)
        ax.plot(*plan.xy[0], "o", color="tab:red")
        ax.plot(*plan.xy[-1], "*", color="tab:red", ms=12)
    save_figure(fig, path, dpi=110)


def register(app: typer.Typer) -> None:
    """Add the command to the main `app`."""
    app.command("plan")(plan_command)
