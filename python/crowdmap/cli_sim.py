"""``crowdmap`` commands for the simulator and the experiments (registered by `cli`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, cast

import numpy as np
import typer
from tqdm import tqdm

from crowdmap._files import check_writable
from crowdmap.errors import InputError
from crowdmap.experiments import MAPPING_DURATION
from crowdmap.sim.scene import Scene, builtin_scenes, load_scene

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

experiment_app = typer.Typer(help="The paper's experiments.", no_args_is_help=True)


def _scene(name: str | None, scene_file: Path | None) -> Scene:
    if name is not None and scene_file is None:
        return load_scene(name)
    if name is None and scene_file is not None:
        return load_scene(scene_file)
    raise InputError("give a scene NAME or --scene-file PATH (one of them)")


def _bar(total: float, desc: str) -> tqdm:
    """A progress bar in simulated seconds (hidden when not on a terminal)."""
    return tqdm(total=round(total), desc=desc, unit="sim s", disable=None, leave=False)


def scenes_command() -> None:
    """List the built-in scenes with size, density and pedestrian count."""
    typer.echo(f"{'name':12s} {'size (m)':>12s} {'ped/m²':>8s} {'people':>7s}  groups")
    for name in builtin_scenes():
        s = load_scene(name)
        x0, y0, x1, y1 = s.bounds
        groups = ", ".join(g.name for g in s.pedestrians)
        typer.echo(
            f"{name:12s} {f'{x1 - x0:g} x {y1 - y0:g}':>12s} {s.density:8.3f} "
            f"{s.n_pedestrians:7d}  {groups}"
        )


def show_scene_command(
    name: SceneArg = None,
    scene_file: SceneFileOpt = None,
    out: Annotated[Path, typer.Option("--out", help="Image to write (PNG/SVG/PDF).")] = Path(
        "scene.png"
    ),
) -> None:
    """Draw a scene: geometry, routes, sources and sinks, robot starts and goals."""
    from crowdmap.plotting import check_figure_path
    from crowdmap.sim.render import plot_scene

    check_figure_path(out, "--out")
    scene = _scene(name, scene_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_scene(scene).savefig(out, dpi=120)
    typer.echo(f"{out}: {scene.name}")


def simulate_command(
    name: SceneArg = None,
    scene_file: SceneFileOpt = None,
    duration: Annotated[
        float, typer.Option("--duration", min=0.1, help="Simulated time, s.")
    ] = 60.0,
    seed: SeedOpt = 0,
    out: Annotated[Path, typer.Option("--out", help="Run file to write (.npz).")] = Path("run.npz"),
    video: Annotated[
        Path | None,
        typer.Option(
            "--video",
            help="Also write an animation (.gif, or .mp4 with ffmpeg).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Simulate a scene with the robot patrolling its route; record everything to a run file."""
    from crowdmap.sim.episode import CrowdEpisode
    from crowdmap.sim.patrol import Patrol
    from crowdmap.sim.run import RunFile, RunRecorder

    check_writable(out, "--out")
    if video is not None:
        from crowdmap.sim.render import check_animation_path

        check_animation_path(video, "--video")
    scene = _scene(name, scene_file)
    episode = CrowdEpisode(scene)
    route = scene.robot.patrol or [s[:2] for s in scene.robot.starts]
    if len(route) < 2:
        raise InputError(f"{scene.name}: the robot needs a patrol route (robot.patrol)")
    patrol = Patrol(route)
    recorder = RunRecorder(scene, episode.config, seed)
    observation, truth = episode.reset(seed=seed)
    recorder.add(observation, truth)
    steps = round(duration / episode.dt)
    with _bar(duration, f"simulating {scene.name}") as bar:
        for k in range(1, steps + 1):
            observation, truth = episode.step(patrol.command(truth.robot_pose))
            recorder.add(observation, truth)
            if k % round(1 / episode.dt) == 0:
                bar.update(1)
    path = recorder.save(out)
    n_hits = len(RunFile.load(path).collision_t)
    typer.echo(
        f"{path}: {duration:g} s of {scene.name}, {scene.n_pedestrians} pedestrians, "
        f"robot contacts: {n_hits}"
    )
    if video is not None:
        from crowdmap.sim.render import animate_run

        typer.echo(f"{animate_run(RunFile.load(path), video)}: animation")


@experiment_app.command("mapping")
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
    resolution: Annotated[float, typer.Option("--resolution", help="Cell side, m.")] = 1.0,
    seed: SeedOpt = 0,
    out: Annotated[Path, typer.Option("--out", help="Folder for figures, maps, result.")] = Path(
        "mapping"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """The mapping experiment: a patrolling robot maps the crowd; score against ground truth."""
    from crowdmap.experiments.mapping import (
        MappingConfig,
        config_dict,
        run_mapping,
        save_figures,
    )

    check_writable(out, "--out", folder=True)
    scene = _scene(name, scene_file)
    config = MappingConfig(
        mapping_duration=duration,
        testing_window=testing_window,
        testing_windows=windows,
        resolution=resolution,
    )
    total = duration + windows * testing_window
    with _bar(total, f"mapping {scene.name}") as bar:
        result = run_mapping(scene, seed, config, progress=lambda t: bar.update(1))
    out.mkdir(parents=True, exist_ok=True)
    figures = save_figures(result, out, f"{scene.name}, seed {seed}")
    result.robot_map.save(out / "robot_map.npz")
    result.truth_map.save(out / "truth_map.npz")
    summary = {"scene": scene.name, "seed": seed, "config": config_dict(config), **result.summary()}
    (out / "result.json").write_text(json.dumps(summary, indent=2) + "\n")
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


@experiment_app.command("localization")
def localization_command(
    name: SceneArg = None,
    scene_file: SceneFileOpt = None,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Seeds (runs) to average.")] = 3,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Localization run, simulated s.")
    ] = 300.0,
    mapping_duration: Annotated[
        float, typer.Option("--mapping-duration", min=10.0, help="Mapping run first, s.")
    ] = MAPPING_DURATION,
    seed: SeedOpt = 0,
    out: Annotated[Path, typer.Option("--out", help="Folder for figures and result.")] = Path(
        "localization"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """The localization experiment (the paper's Table 1): odometry, AMCL, crowd, fused."""
    from crowdmap.experiments.localization import (
        METHODS,
        PAPER_MSE,
        LocalizationConfig,
        run_localization,
        save_figures,
        summarize,
    )
    from crowdmap.experiments.mapping import MappingConfig, run_mapping

    check_writable(out, "--out", folder=True)
    scene = _scene(name, scene_file)
    config = LocalizationConfig(duration=duration, mapping_duration=mapping_duration)
    runs = []
    with _bar(mapping_duration + seeds * duration, f"localizing in {scene.name}") as bar:
        # One map per scene (mapping seed + 1000), shared by every seed, as in reproduce.
        mapping = MappingConfig(mapping_duration=mapping_duration, testing_windows=0)
        flow_map = run_mapping(
            scene, seed + 1000, mapping, progress=lambda t: bar.update(1)
        ).robot_map
        for s in range(seed, seed + seeds):
            runs.append(
                run_localization(scene, s, config, flow_map, progress=lambda t: bar.update(1))
            )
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
    (out / "result.json").write_text(json.dumps(result, indent=2) + "\n")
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


def register(app: typer.Typer) -> None:
    """Add these commands to the main `app`."""
    app.command("scenes")(scenes_command)
    app.command("show-scene")(show_scene_command)
    app.command("simulate")(simulate_command)
    app.add_typer(experiment_app, name="experiment")
