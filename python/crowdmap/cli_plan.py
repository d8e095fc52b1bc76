"""``crowdmap plan`` and ``crowdmap experiment navigation`` (registered by `cli`)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, cast

import numpy as np
import typer
from tqdm import tqdm

from crowdmap._files import check_writable
from crowdmap.errors import InputError
from crowdmap.experiments import MAPPING_DURATION
from crowdmap.flowmap import FlowMap
from crowdmap.planning.costmap import Costmap
from crowdmap.planning.planners import PLANNERS, Plan

PlannerOpt = Annotated[
    str, typer.Option("--planner", help=f"One of: {', '.join(PLANNERS)}.", show_default=True)
]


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


def _names(text: str, allowed: tuple[str, ...], name: str) -> tuple[str, ...]:
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in items if t not in allowed]
    if bad or not items or len(set(items)) != len(items):
        raise InputError(
            f"{name}: expected a comma-separated list of distinct names from "
            f"{', '.join(allowed)}, got {text!r}"
        )
    return items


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
    planner: PlannerOpt = "crowdplanner",
    resolution: Annotated[
        float, typer.Option("--resolution", min=0.01, help="Planning cell, m.")
    ] = 0.5,
    inflation: Annotated[
        float | None,
        typer.Option(
            "--inflation",
            min=0.0,
            help="Blocking radius around geometry, m [default: robot radius + 0.1].",
            show_default=False,
        ),
    ] = None,
    snap: Annotated[
        bool, typer.Option("--snap", help="Move a blocked start/goal to the nearest free cell.")
    ] = False,
    heuristic: Annotated[
        str, typer.Option("--heuristic", help="admissible (c_min x distance) or paper.")
    ] = "admissible",
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot", help="Also draw the path on the map (PNG/SVG/PDF).", show_default=False
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Plan a path on a flow map and a static layer; print it (world m), its cost and length.

    Without --scene, --scene-file or --ros-map the flow map alone says where one can go
    (the paper's flow-only mode: cells where nobody was seen are blocked).
    """
    from crowdmap.grid import Grid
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
        from crowdmap.cli_sim import _scene
        from crowdmap.sim.occupancy import occupancy_grid

        sc = _scene(scene, scene_file)  # exactly one of them, checked above
        occupancy, radius, extent = occupancy_grid(sc), sc.robot.radius, sc.bounds
    elif ros_map is not None:
        occupancy = read_ros_map(ros_map)
        extent = occupancy[0].extent
    params = CostParams(
        heuristic=heuristic, unobserved_penalty=np.inf if occupancy is None else 1.0
    )
    grid = Grid.from_extent(extent, resolution)
    costmap = Costmap.build(
        grid,
        occupancy,
        flow_map,
        inflation=radius + 0.1 if inflation is None else inflation,
        params=params,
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
    fig.savefig(path, dpi=110)


def navigation_command(
    name: Annotated[
        str | None, typer.Argument(metavar="NAME", help="A built-in scene.", show_default=False)
    ] = None,
    scene_file: Annotated[
        Path | None,
        typer.Option("--scene-file", help="A scene YAML instead of NAME.", show_default=False),
    ] = None,
    runs: Annotated[int, typer.Option("--runs", min=1, help="(task, crowd seed) pairs.")] = 5,
    localizers: Annotated[
        str, typer.Option("--localizers", help="Comma-separated: ground-truth, amcl, crowd.")
    ] = "ground-truth,amcl,crowd",
    planners: Annotated[
        str, typer.Option("--planners", help=f"Comma-separated: {', '.join(PLANNERS)}.")
    ] = ",".join(PLANNERS),
    mapping_duration: Annotated[
        float, typer.Option("--mapping-duration", min=10.0, help="Mapping run first, s.")
    ] = MAPPING_DURATION,
    seed: Annotated[int, typer.Option("--seed", min=0, help="First crowd seed.")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Folder for figures and results.")] = Path(
        "navigation"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """The navigation experiment (the paper's Table 2): localizers x planners."""
    from crowdmap.cli_sim import _scene
    from crowdmap.experiments.navigation import (
        NAV_LOCALIZERS,
        NavigationConfig,
        run_experiment,
        save_figures,
        summarize,
    )

    check_writable(out, "--out", folder=True)
    scene = _scene(name, scene_file)
    locs = _names(localizers, NAV_LOCALIZERS, "--localizers")
    plans = _names(planners, PLANNERS, "--planners")
    config = NavigationConfig(mapping_duration=mapping_duration)
    total = runs * len(locs) * len(plans)
    with tqdm(total=total, desc=f"navigating in {scene.name}", unit="run", disable=None) as bar:
        bar.set_postfix_str("mapping")
        flow_map, results = run_experiment(
            scene, runs, locs, plans, seed, config, progress=lambda r: bar.update(1)
        )
    records = [r.record(with_paths=True) for r in results]
    summary = summarize(records)
    out.mkdir(parents=True, exist_ok=True)
    flow_map.save(out / "flowmap.npz")
    figures = save_figures(scene, records, summary, out)
    document = {
        "scene": scene.name,
        "runs": runs,
        "seeds": list(range(seed, seed + runs)),
        "config": config.as_dict(),
        "summary": summary,
        "records": records,
    }
    (out / "result.json").write_text(json.dumps(strict_json(document), indent=2) + "\n")
    if as_json:
        typer.echo(json.dumps(strict_json(summary)))
        return
    typer.echo(f"{scene.name}, {runs} runs per combination")
    typer.echo(
        f"  {'localizer/planner':30s} {'success':>8s} {'95% CI':>13s} {'#CA':>12s} "
        f"{'coll.':>5s} {'t.out':>5s} {'stuck':>5s} {'stops':>5s} {'time':>6s}"
    )
    for key, m in summary.items():
        lo, hi = cast("tuple[float, float]", m["success_ci"])  # summarize's Wilson interval
        typer.echo(
            f"  {key:30s} {m['success_rate']:8.2f} {f'[{lo:.2f}, {hi:.2f}]':>13s} "
            f"{m['ca_actions_mean']:6.1f} ({m['ca_actions_std']:4.1f}) {m['collisions']:5d} "
            f"{m['timeouts']:5d} {m['stuck']:5d} {m['runs_with_stops']:5d} "
            f"{m['time_to_goal_mean']:6.1f}"
        )
    typer.echo(f"{out}: " + ", ".join(p.name for p in figures) + ", flowmap.npz, result.json")


def register(app: typer.Typer, experiment_app: typer.Typer) -> None:
    """Add these commands to the main `app` and its ``experiment`` group."""
    app.command("plan")(plan_command)
    experiment_app.command("navigation")(navigation_command)
