"""``crowdmap scenes``, ``show-scene`` and ``simulate``: the simulator's scenes and runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from crowdmap._files import check_distinct, check_writable, npz_path, save_figure
from crowdmap.cli._common import SceneArg, SceneFileOpt, SeedOpt, scene_from, sim_progress
from crowdmap.errors import InputError
from crowdmap.sim.scene import builtin_scenes, load_scene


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
    scene = scene_from(name, scene_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure(plot_scene(scene), out, dpi=120)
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
    rerun: Annotated[
        Path | None,
        typer.Option(
            "--rerun",
            help="Also write the run as a rerun recording (.rrd) to scrub through with "
            "`rerun FILE`.",
            show_default=False,
        ),
    ] = None,
    rosbag: Annotated[
        Path | None,
        typer.Option(
            "--rosbag",
            help="Also write the run as a ROS 2 bag (a new folder): /odom, /tf, the tracked "
            "people (/tracked_persons, robot frame) and the true pose (/ground_truth).",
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
    if rerun is not None:
        from crowdmap.rerun_log import check_recording_path

        check_recording_path(rerun, "--rerun")
    if rosbag is not None:
        from crowdmap._extras import require

        require("rosbags", "ros")
        check_writable(rosbag, "--rosbag", folder=True)
        if rosbag.exists():
            raise InputError(f"--rosbag {rosbag}: exists; a bag is written into a new folder")
    check_distinct(
        {
            "--out": [npz_path(out)],
            "--video": [] if video is None else [video],
            "--rerun": [] if rerun is None else [rerun],
            "--rosbag": [] if rosbag is None else [rosbag],
        }
    )
    scene = scene_from(name, scene_file)
    episode = CrowdEpisode(scene)
    route = scene.robot.patrol or [s[:2] for s in scene.robot.starts]
    if len(route) < 2:
        raise InputError(f"{scene.name}: the robot needs a patrol route (robot.patrol)")
    patrol = Patrol(route)
    recorder = RunRecorder(scene, episode.config, seed)
    observation, truth = episode.reset(seed=seed)
    recorder.add(observation, truth)
    steps = round(duration / episode.dt)
    with sim_progress(duration, f"simulating {scene.name}") as bar:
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
    if rerun is not None:
        from crowdmap.rerun_log import log_run

        typer.echo(f"{log_run(RunFile.load(path), rerun)}: rerun recording")
    if rosbag is not None:
        from crowdmap.datasets.rosbag import write_rosbag

        run = RunFile.load(path)
        bag = write_rosbag(
            rosbag,
            run.time,
            run.odometry,
            run.seen_t,
            run.seen_id,
            run.seen_xy,
            truth=run.robot_pose,
        )
        typer.echo(f"{bag}: ROS 2 bag")


def register(app: typer.Typer) -> None:
    """Add the commands to the main `app`."""
    app.command("scenes")(scenes_command)
    app.command("show-scene")(show_scene_command)
    app.command("simulate")(simulate_command)
