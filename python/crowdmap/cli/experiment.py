"""``crowdmap experiment mapping | localization | navigation``: the paper's experiments."""

from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path
from typing import Annotated, cast

import numpy as np
import typer
from tqdm import tqdm

from crowdmap._files import check_writable, write_text
from crowdmap.cli._common import (
    DEFAULT_BORROW_NEIGHBOURS,
    DEFAULT_MAPPING_PLANNERS,
    BorrowNeighboursOpt,
    JsonOpt,
    MappingDurationOpt,
    MappingPlannersOpt,
    ResolutionOpt,
    SceneArg,
    SceneFileOpt,
    SeedOpt,
    parse_names,
    scene_from,
    sim_progress,
    strict_json,
)
from crowdmap.experiments import MAPPING_DURATION
from crowdmap.planning.planners import PLANNERS


def mapping_command(
    name: SceneArg = None,
    scene_file: SceneFileOpt = None,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Mapping stage, simulated s.")
    ] = MAPPING_DURATION,
    testing_window: Annotated[
        float, typer.Option("--testing-window", min=1.0, help="Each testing window, s.")
    ] = 60.0,
    windows: Annotated[int, typer.Option("--windows", min=1, help="Testing windows.")] = 2,
    resolution: ResolutionOpt = 1.0,
    seed: SeedOpt = 0,
    out: Annotated[Path, typer.Option("--out", help="Folder for figures, maps, result.")] = Path(
        "mapping"
    ),
    as_json: JsonOpt = False,
) -> None:
    """The mapping experiment: a patrolling robot maps the crowd; score against ground truth."""
    from crowdmap.experiments.mapping import (
        MappingConfig,
        config_dict,
        run_mapping,
        save_figures,
    )

    check_writable(out, "--out", folder=True)
    scene = scene_from(name, scene_file)
    config = MappingConfig(
        mapping_duration=duration,
        testing_window=testing_window,
        testing_windows=windows,
        resolution=resolution,
    )
    total = duration + windows * testing_window
    with sim_progress(total, f"mapping {scene.name}") as bar:
        result = run_mapping(scene, seed, config, progress=lambda t: bar.update(1))
    out.mkdir(parents=True, exist_ok=True)
    figures = save_figures(result, out, f"{scene.name}, seed {seed}")
    result.robot_map.save(out / "robot_map.npz")
    result.truth_map.save(out / "truth_map.npz")
    summary = {"scene": scene.name, "seed": seed, "config": config_dict(config), **result.summary()}
    write_text(out / "result.json", json.dumps(summary, indent=2) + "\n")
    if as_json:
        typer.echo(json.dumps({k: v for k, v in summary.items() if k != "curve"}))
        return
    s = result.summary()
    coverage = cast(float, s["mapping_coverage"])  # a float, as are the q values
    typer.echo(
        f"{scene.name}: mapping q̂ {s['mapping_q_hat_covered']:.3f} / q "
        f"{s['mapping_q_covered']:.3f} on the {np.round(100 * coverage)}% of "
        f"ground-truth cells mapped; testing q̂ {s['testing_q_hat_covered']:.3f} / q "
        f"{s['testing_q_covered']:.3f} (uninformed q {s['uninformed_q_covered']:.3f})"
    )
    typer.echo(
        f"{out}: " + ", ".join(p.name for p in figures) + ", robot_map.npz, "
        "truth_map.npz, result.json"
    )


def localization_command(
    name: SceneArg = None,
    scene_file: SceneFileOpt = None,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Seeds (runs) to average.")] = 3,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Localization run, simulated s.")
    ] = 300.0,
    mapping_duration: MappingDurationOpt = MAPPING_DURATION,
    seed: SeedOpt = 0,
    out: Annotated[Path, typer.Option("--out", help="Folder for figures and result.")] = Path(
        "localization"
    ),
    rerun: Annotated[
        Path | None,
        typer.Option(
            "--rerun",
            help="Also record every seed's run to this .rrd file (rerun): the people, the "
            "true pose and each method's estimate and particles.",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """The localization experiment (the paper's Table 1): odometry, AMCL, crowd, fused."""
    from crowdmap.experiments.localization import (
        METHODS,
        PAPER_MSE,
        LocalizationConfig,
        LocalizationStep,
        run_localization,
        save_figures,
        summarize,
    )
    from crowdmap.experiments.mapping import MappingConfig, run_mapping

    check_writable(out, "--out", folder=True)
    if rerun is not None:
        from crowdmap.rerun_log import check_recording_path

        check_recording_path(rerun, "--rerun")
    scene = scene_from(name, scene_file)
    config = LocalizationConfig(duration=duration, mapping_duration=mapping_duration)
    runs = []
    log = None
    if rerun is not None:
        from crowdmap.rerun_log import RerunLog

        log = RerunLog(rerun, scene)

    def record(step: LocalizationStep, run: str) -> None:
        assert log is not None
        log.step(step.time, step.people, step.truth, run=run)
        for method, pose in step.estimates.items():
            log.estimate(step.time, method, pose, step.particles.get(method), run=run)

    try:  # an interrupted or failed run leaves no half-written recording
        with sim_progress(
            mapping_duration + seeds * duration, f"localizing in {scene.name}"
        ) as bar:
            # One map per scene (mapping seed + 1000), shared by every seed, as in reproduce.
            mapping = MappingConfig(mapping_duration=mapping_duration, testing_windows=0)
            flow_map = run_mapping(
                scene, seed + 1000, mapping, progress=lambda t: bar.update(1)
            ).robot_map
            if log is not None:
                log.flow_map(flow_map)
            for s in range(seed, seed + seeds):
                watch = None if log is None else partial(record, run=f"seed{s}")
                runs.append(
                    run_localization(
                        scene, s, config, flow_map, progress=lambda t: bar.update(1), on_step=watch
                    )
                )
    except BaseException:
        if log is not None:
            log.abort()
        raise
    if log is not None:
        log.close()
    summary = summarize(runs)
    out.mkdir(parents=True, exist_ok=True)
    seeds_text = f"{seeds} seed{'s' if seeds > 1 else ''}"
    figures = save_figures(runs, out, f"{scene.name}, {seeds_text}")
    result = {
        "scene": scene.name,
        "seeds": list(range(seed, seed + seeds)),
        "duration": duration,
        **summary,
        "paper_mse": PAPER_MSE.get(scene.name, {}),
    }
    write_text(out / "result.json", json.dumps(result, indent=2) + "\n")
    if as_json:
        typer.echo(json.dumps(summary))
        return
    typer.echo(f"{scene.name}, {seeds_text} x {duration:g} s: MSE (m²) mean ± std")
    for method in METHODS:
        m = summary[method]
        paper = PAPER_MSE.get(scene.name, {}).get(method)
        ref = f"   paper {paper:.3f}" if paper is not None else ""
        typer.echo(
            f"  {method:9s} {m['mse']:8.3f} ± {m['mse_std']:.3f}   rmse {m['rmse']:.2f} m"
            f"   final {m['final_error']:.2f} m{ref}"
        )
    typer.echo(f"{out}: " + ", ".join(p.name for p in figures) + ", result.json")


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
        float,
        typer.Option(
            "--mapping-duration",
            min=10.0,
            help="Mapping run first, s per loop through the tasks it drives "
            "(NavigationConfig.mapping_planners).",
        ),
    ] = MAPPING_DURATION,
    mapping_planners: MappingPlannersOpt = DEFAULT_MAPPING_PLANNERS,
    borrow_neighbours: BorrowNeighboursOpt = DEFAULT_BORROW_NEIGHBOURS,
    seed: Annotated[int, typer.Option("--seed", min=0, help="First crowd seed.")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Folder for figures and results.")] = Path(
        "navigation"
    ),
    rerun: Annotated[
        Path | None,
        typer.Option(
            "--rerun",
            help="Also record the first run of every combination to this .rrd file (rerun).",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """The navigation experiment (the paper's Table 2): localizers x planners."""
    from crowdmap.experiments.navigation import (
        NAV_LOCALIZERS,
        NavigationConfig,
        navigation_map,
        run_experiment,
        save_figures,
        summarize,
    )

    check_writable(out, "--out", folder=True)
    if rerun is not None:
        from crowdmap.rerun_log import check_recording_path

        check_recording_path(rerun, "--rerun")
    scene = scene_from(name, scene_file)
    locs = parse_names(localizers, NAV_LOCALIZERS, "--localizers")
    plans = parse_names(planners, PLANNERS, "--planners")
    mapping = parse_names(mapping_planners, PLANNERS, "--mapping-planners")
    config = NavigationConfig(
        mapping_duration=mapping_duration,
        mapping_planners=mapping,
        borrow_neighbours=borrow_neighbours,
    )
    total = runs * len(locs) * len(plans)
    log = None
    if rerun is not None:
        from crowdmap.rerun_log import RerunLog

        log = RerunLog(rerun, scene)
    try:  # an interrupted or failed run leaves no half-written recording
        with tqdm(total=total, desc=f"navigating in {scene.name}", unit="run", disable=None) as bar:
            bar.set_postfix_str("mapping")
            flow_map, results = run_experiment(
                scene,
                runs,
                locs,
                plans,
                seed,
                config,
                progress=lambda r: bar.update(1),
                on_step=None
                if log is None
                else lambda key, s: log.step(
                    s.time, s.people, s.truth, s.estimate, s.particles, s.path, run=key
                ),
            )
    except BaseException:
        if log is not None:
            log.abort()
        raise
    if log is not None:
        # the map the robot drove on (smoothed unless --maps-as-mapped), not the stored one
        driven = navigation_map(flow_map, config)
        assert driven is not None  # a map in, a map out
        log.flow_map(driven)
        log.close()
        typer.echo(f"{rerun}: rerun recording of the first run of each combination")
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
    write_text(out / "result.json", json.dumps(strict_json(document), indent=2) + "\n")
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
            f"{_seconds(m['time_to_goal_mean'])}"
        )
    typer.echo(f"{out}: " + ", ".join(p.name for p in figures) + ", flowmap.npz, result.json")


def register(app: typer.Typer) -> None:
    """Add ``crowdmap experiment`` and its commands to the main `app`."""
    experiment_app = typer.Typer(help="The paper's experiments.", no_args_is_help=True)
    experiment_app.command("mapping")(mapping_command)
    experiment_app.command("localization")(localization_command)
    experiment_app.command("navigation")(navigation_command)
    app.add_typer(experiment_app, name="experiment")


def _seconds(value: object) -> str:
    """A mean time, s, in 6 characters; ``-`` when there is none (no run succeeded)."""
    t = float(cast("float", value))
    return f"{t:6.1f}" if math.isfinite(t) else f"{'-':>6s}"
