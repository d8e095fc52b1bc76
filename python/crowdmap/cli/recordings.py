"""``crowdmap map``, ``evaluate-map`` and ``replay-localize``: maps from recorded crowds."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from tqdm import tqdm

from crowdmap._files import (
    check_distinct,
    check_writable,
    npz_path,
    save_figure,
    write_text,
)
from crowdmap.cli._common import (
    JsonOpt,
    ResolutionOpt,
    SeedOpt,
    parse_point,
    parse_pose,
    strict_json,
)
from crowdmap.cliff import CliffMap, cliff_components, write_cliff
from crowdmap.datasets import FORMATS, read_tracks
from crowdmap.datasets.synthetic import two_lane_corridor
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap
from crowdmap.mapper import DIRECTIONS, SELECTIONS, CrowdMapper, watch_recording
from crowdmap.metrics import held_out_score
from crowdmap.observations import observations_from_tracks
from crowdmap.tracks import Tracks

if TYPE_CHECKING:
    from crowdmap.experiments.replay import ReplayResult

#: m/s: faster than a sprinter (about 12 m/s at the top), so no pedestrian's movement
SPRINT_SPEED = 12.0

# Choices as enums, which is how typer shows and checks them; values come from the library,
# so the members are no literals (hence the ignores: mypy's Enum() wants them written out)
# and the defaults below take members by name.
Format = Enum("Format", {f: f for f in FORMATS}, type=str)  # type: ignore[misc]

Selection = Enum("Selection", {s: s for s in SELECTIONS}, type=str)  # type: ignore[misc]

Directions = Enum("Directions", {"d" + d: d for d in DIRECTIONS}, type=str)  # type: ignore[misc]

DataArg = Annotated[
    list[Path] | None,
    typer.Argument(
        help="Recordings: obsmat.txt / frame-id-x-y files or dataset folders holding "
        "obsmat.txt (e.g. an ETH/UCY scene folder); ATC or THÖR CSV files or ROS 2 bags "
        "with --format.",
        show_default=False,
    ),
]

FormatOpt = Annotated[
    Format,
    typer.Option(
        "--format",
        help="File format: obsmat (ETH/UCY, 8 columns), fidxy (frame id x y), atc "
        "(ATC shopping-centre CSV, 6 or 8 columns), thor (THÖR / THÖR-MAGNI motion capture) or "
        "rosbag (a ROS 2 bag's tracked people).",
    ),
]

FrameRateOpt = Annotated[
    float | None,
    typer.Option(
        "--frame-rate",
        help="Frame numbers per second, Hz: time = (frame - first frame) / rate. "
        "Default 25 for obsmat; required for fidxy.",
        show_default=False,
    ),
]


PeopleTopicOpt = Annotated[
    str | None,
    typer.Option(
        "--people-topic",
        help="rosbag: the tracked people's topic (default: the bag's only one; among several, "
        "/people or spencer's).",
        show_default=False,
    ),
]
OdometryTopicOpt = Annotated[
    str | None,
    typer.Option(
        "--odometry-topic",
        help="rosbag: the odometry topic (default: the bag's only one; among several, /odom).",
        show_default=False,
    ),
]
BagFrameOpt = Annotated[
    str | None,
    typer.Option(
        "--frame",
        help="rosbag: the frame to read the people in, one tf connects to theirs, e.g. map "
        "(default: the odometry frame).",
        show_default=False,
    ),
]


def _load_tracks(
    paths: list[Path],
    fmt: str,
    frame_rate: float | None,
    topics: tuple[str | None, str | None, str | None] = (None, None, None),
) -> list[Tracks]:
    return [
        read_tracks(p, fmt, frame_rate, *topics)  # topics: people, odometry, frame
        for p in tqdm(paths, desc="reading", unit="file", disable=None, leave=False)
    ]


def map_command(
    data: DataArg = None,
    out: Annotated[Path, typer.Option("--out", help="Output flow map (.npz).")] = Path(
        "flowmap.npz"
    ),
    fmt: FormatOpt = Format["obsmat"],
    frame_rate: FrameRateOpt = None,
    people_topic: PeopleTopicOpt = None,
    odometry_topic: OdometryTopicOpt = None,
    frame: BagFrameOpt = None,
    dt: Annotated[float, typer.Option("--dt", help="Observation window Δt, s.")] = 1.0,
    stride: Annotated[
        float | None,
        typer.Option(
            "--stride",
            help="Time between window starts on one track, s (default: Δt, no overlap).",
            show_default=False,
        ),
    ] = None,
    resolution: ResolutionOpt = 1.0,
    origin: Annotated[
        str,
        typer.Option(
            "--origin",
            help="X,Y: a point the grid lines pass through, m (-0.5,-0.5 with 1 m cells "
            "centres cells on integer coordinates, as CLiFF-maps).",
        ),
    ] = "0,0",
    max_clusters: Annotated[
        int, typer.Option("--max-clusters", min=1, help="Most flow modes per cell (N_c).")
    ] = 4,
    selection: Annotated[
        Selection,
        typer.Option(
            "--selection",
            help="How K is chosen per cell: mean (per-observation WSS < threshold), paper "
            "(the paper's absolute WSS), bic (information criterion), q (the highest "
            "held-out q, by cross-validation within the cell).",
        ),
    ] = Selection["mean"],
    wss_threshold: Annotated[
        float,
        typer.Option(
            "--wss-threshold",
            help="Elbow threshold on the within-cluster sum of squares of velocities, (m/s)^2.",
        ),
    ] = 0.5,
    directions: Annotated[
        Directions,
        typer.Option(
            "--directions",
            help="continuous: cluster mean directions; 8: snap to the 8 compass directions.",
        ),
    ] = Directions["dcontinuous"],
    min_speed: Annotated[
        float,
        typer.Option(
            "--min-speed",
            min=0.0,
            help="Observations slower than this, m/s, are counted but not mapped "
            "(standing people have no direction).",
        ),
    ] = 0.2,
    borrow_neighbours: Annotated[
        bool,
        typer.Option(
            "--borrow-neighbours",
            metavar="",
            help="Spatial smoothing: a cell without modes takes those of its busiest "
            "neighbour that has modes.",
        ),
    ] = False,
    until: Annotated[
        float | None,
        typer.Option(
            "--until",
            help="Use only observations starting before this time, s from each recording's "
            "first frame (map the past, score the rest with evaluate-map --from).",
            show_default=False,
        ),
    ] = None,
    half_life: Annotated[
        float | None,
        typer.Option(
            "--half-life",
            help="Forget exponentially: an observation's weight halves every this many "
            "seconds before the newest one (default: keep everything). Several recordings "
            "are placed on one time line by their clock (ATC files, ROS bags).",
            show_default=False,
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also draw the map to this image (PNG/SVG/PDF). Over the scene's "
            "reference.png when a single dataset folder with reference.png and H.txt is given.",
            show_default=False,
        ),
    ] = None,
    ros: Annotated[
        Path | None,
        typer.Option(
            "--ros",
            help="Also export traversability for ROS map_server to this .pgm (+ .yaml).",
            show_default=False,
        ),
    ] = None,
    cliff_out: Annotated[
        Path | None,
        typer.Option(
            "--cliff",
            help="Also write the map as a CLiFF-map CSV (one row per mode) for CLiFF tools.",
            show_default=False,
        ),
    ] = None,
    seed: SeedOpt = 0,
) -> None:
    """Build a crowd-flow map from recordings (or, with no DATA, from a synthetic corridor)."""
    if plot is not None:
        from crowdmap.plotting import check_figure_path

        check_figure_path(plot, "--plot")
    check_writable(out, "--out")
    if half_life is not None and not (np.isfinite(half_life) and half_life > 0):
        raise InputError(f"--half-life: expected a time > 0 s, got {half_life:g}")
    if ros is not None:
        check_writable(ros, "--ros")
    if cliff_out is not None:
        check_writable(cliff_out, "--cliff")
    check_distinct(
        {
            "--out": [npz_path(out)],
            "--cliff": [] if cliff_out is None else [cliff_out],
            "--ros": [] if ros is None else [ros.with_suffix(".pgm"), ros.with_suffix(".yaml")],
            "--plot": [] if plot is None else [plot],
        }
    )
    mapper = CrowdMapper(
        resolution=resolution,
        origin=tuple(parse_point(origin, "--origin")),
        max_clusters=max_clusters,
        selection=selection.value,
        wss_threshold=wss_threshold,
        directions=directions.value,
        min_speed=min_speed,
        dt=dt,
        seed=seed,
        borrow_neighbours=borrow_neighbours,
        half_life=half_life,
    )
    if data:
        all_tracks = _load_tracks(
            data, fmt.value, frame_rate, (people_topic, odometry_topic, frame)
        )
    else:
        all_tracks = [two_lane_corridor(seed=seed)]
        typer.echo(f"no DATA given: mapping a {all_tracks[0].source}")
    if half_life is not None and len(all_tracks) > 1:
        unclocked = next((tr.source for tr in all_tracks if tr.clock is None), None)
        if unclocked is not None:
            raise InputError(
                f"--half-life: {unclocked} has no clock (its time counts from its own first "
                "frame), so several recordings cannot be put in order; give one recording, "
                "or ATC files or ROS bags"
            )
    for tracks in all_tracks:
        obs, start = observations_from_tracks(
            tracks, dt=dt, stride=stride, until=until, return_time=True
        )
        # forgetting ages each observation from its window's start on the shared clock
        when = start + (tracks.clock or 0.0) if half_life is not None else None
        mapper.partial_fit(obs, source=tracks.source, time=when)
        watch_recording(mapper, tracks, until)
    if until is not None and mapper.n_observations_ == 0:
        raise InputError(
            f"--until {until:g}: no observation starts before it (time counts from each "
            "recording's first frame)"
        )
    flow_map = mapper.flow_map()
    if cliff_out is not None:
        cliff_components(flow_map)  # the one way writing it can fail: before any output
    written = flow_map.save(out)
    n_modes = flow_map.n_modes
    typer.echo(
        f"{written}: {flow_map.grid.shape[0]}x{flow_map.grid.shape[1]} cells of "
        f"{resolution:g} m, {int(np.sum(n_modes > 0))} with flow "
        f"({float(n_modes[n_modes > 0].mean()) if np.any(n_modes) else 0:.2f} directions each); "
        f"{mapper.n_observations_} observations, {mapper.n_slow_} slower than "
        f"{min_speed:g} m/s, {mapper.n_outside_} outside the map"
        + ("" if half_life is None else f"; forgetting with a half-life of {half_life:g} s")
    )
    if plot is not None:
        _plot(flow_map, data, plot)
    if ros is not None:
        pgm, yaml = flow_map.to_ros_map(ros)
        typer.echo(f"{pgm}, {yaml}: ROS map_server traversability")
    if cliff_out is not None:
        typer.echo(f"{write_cliff(flow_map, cliff_out)}: CLiFF-map CSV")


def _plot(flow_map: FlowMap, data: list[Path] | None, path: Path) -> None:
    from crowdmap.plotting import plot_flow_map, read_homography

    background = homography = None
    folder = data[0] if data and len(data) == 1 and data[0].is_dir() else None
    if folder and (folder / "reference.png").is_file() and (folder / "H.txt").is_file():
        import matplotlib.image

        background = matplotlib.image.imread(folder / "reference.png")
        homography = read_homography(folder / "H.txt")
    fig = plot_flow_map(flow_map, background=background, homography=homography)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120)
    typer.echo(f"{path}: flow map figure")


def evaluate_map_command(
    map_path: Annotated[
        Path,
        typer.Argument(
            metavar="MAP",
            help="A crowdmap flow map (.npz), or a CLiFF-map (.csv, one row per component), "
            "whose NLL is then its own semi-wrapped normal mixture's.",
        ),
    ],
    data: DataArg = None,
    fmt: FormatOpt = Format["obsmat"],
    frame_rate: FrameRateOpt = None,
    people_topic: PeopleTopicOpt = None,
    odometry_topic: OdometryTopicOpt = None,
    frame: BagFrameOpt = None,
    start: Annotated[
        float | None,
        typer.Option(
            "--from",
            help="Score only observations starting at or after this time, s from each "
            "recording's first frame.",
            show_default=False,
        ),
    ] = None,
    min_speed: Annotated[
        float | None,
        typer.Option(
            "--min-speed",
            min=0.0,
            help="Skip (and count) observations slower than this, m/s. Default: the value the "
            "map was built with, so standing people are excluded the same way (0 for a "
            "CLiFF-map or a map that does not record it).",
            show_default=False,
        ),
    ] = None,
    gamma: Annotated[
        float, typer.Option("--gamma", min=0.0, help="Penalty per extra direction in q.")
    ] = 0.5,
    concentration: Annotated[
        float,
        typer.Option(
            "--concentration",
            min=0.0,
            help="Score the NLL with the Dirichlet-process predictive density of this "
            "concentration alpha, in movements: a cell of n movements gives alpha / (n + "
            "alpha) of its density to the fallback (FlowMap.log_density). 0: the mixture "
            "alone, as the maps-of-dynamics literature scores it.",
        ),
    ] = 0.0,
    cliff_resolution: Annotated[
        float | None,
        typer.Option(
            "--cliff-resolution",
            help="Cell side of a CLiFF-map (.csv), m. Default 1, the published ATC maps'.",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Score held-out observations against a map: mean q_hat, q, NLL, coverage, directions."""
    if not data:
        raise InputError("evaluate-map: give at least one recording (DATA) to score")
    cliff = None
    if map_path.suffix.lower() == ".csv":
        res = 1.0 if cliff_resolution is None else cliff_resolution
        if not (np.isfinite(res) and res > 0):
            raise InputError(f"--cliff-resolution: expected a cell side > 0 m, got {res:g}")
        cliff = CliffMap.read(map_path, res)
        flow_map = cliff.to_flow_map()
    elif cliff_resolution is not None:
        raise InputError(
            f"--cliff-resolution: applies to a CLiFF-map (.csv), not to {map_path.name} "
            "(a crowdmap map records its own resolution)"
        )
    else:
        flow_map = FlowMap.load(map_path)
    params = flow_map.meta.get("crowdmap_mapper", {})
    dt = float(params.get("dt", 1.0))
    speed_floor = float(params.get("min_speed", 0.0)) if min_speed is None else min_speed
    obs = np.concatenate(
        [
            observations_from_tracks(t, dt=dt, start=start)
            for t in _load_tracks(
                data, fmt.value, frame_rate, (people_topic, odometry_topic, frame)
            )
        ]
    )
    score = held_out_score(
        flow_map, obs, gamma, speed_floor, dt, density=cliff, concentration=concentration
    )
    result: dict[str, object] = {
        **score.as_dict(),
        "min_speed": speed_floor,
        "concentration": concentration,
    }
    repairs = ""
    if cliff is not None:
        result |= {
            "repaired_covariances": cliff.n_repaired,
            "renormalised_cells": cliff.n_renormalised,
        }
        repairs = (
            f"\nCLiFF-map: {cliff.n_repaired} covariances raised to positive definite, "
            f"{cliff.n_renormalised} cells' weights rescaled to sum to 1"
        )
    if score.n_observations and score.coverage < 0.5:
        # as replay-localize: most of the data off the map is a map of another place or frame
        share = "none" if score.coverage == 0 else f"only {100 * score.coverage:.1f} %"
        typer.echo(
            f"crowdmap: warning: {share} of the {score.n_observations} movements start in a "
            "mapped cell: does the map cover the data (same place, frame and units)?",
            err=True,
        )
    fast = obs[:, 2] / dt > SPRINT_SPEED
    if fast.any():
        # a tracking error (an identity swap, a jump) or data in other units: such a
        # movement's density is near zero under any map, so it alone can decide the NLL
        typer.echo(
            f"crowdmap: warning: {np.count_nonzero(fast)} movements are faster than "
            f"{SPRINT_SPEED:g} m/s (the fastest {np.max(obs[:, 2]) / dt:.3g} m/s), no "
            "pedestrian's pace: tracking errors, or positions in other units? One alone can "
            "decide the mean NLL",
            err=True,
        )
    if as_json:
        typer.echo(json.dumps(strict_json(result)))
        return
    typer.echo(
        f"q_hat {score.q_hat:.3f}   q {score.q:.3f}   coverage {score.coverage:.3f}   "
        f"nll{f' (alpha {concentration:g})' if concentration else ''} {score.nll:.3f} "
        f"(mapped cells {score.nll_mapped:.3f})   "
        f"directions/cell {score.mean_directions:.2f}\n"
        f"{score.n_observations} observations scored, {score.n_slow} slower than "
        f"{speed_floor:g} m/s skipped{repairs}"
    )


def replay_localize_command(
    data: Annotated[
        Path,
        typer.Argument(help="A recording (obsmat.txt or a dataset folder), or a ROS 2 bag."),
    ],
    map_path: Annotated[Path, typer.Option("--map", help="Flow map built before --from (.npz).")],
    fmt: FormatOpt = Format["obsmat"],
    frame_rate: FrameRateOpt = None,
    people_topic: PeopleTopicOpt = None,
    odometry_topic: OdometryTopicOpt = None,
    truth_topic: Annotated[
        str | None,
        typer.Option(
            "--truth-topic",
            help="rosbag: an odometry topic with the robot's true pose in the map's frame "
            "(a simulator's or motion capture's), to measure errors and start from.",
            show_default=False,
        ),
    ] = None,
    start_pose: Annotated[
        str | None,
        typer.Option(
            "--start-pose",
            help="rosbag: X,Y,YAW, the robot's pose in the map's frame at the first step, "
            "m, m, rad (default: the truth's).",
            show_default=False,
        ),
    ] = None,
    start: Annotated[
        float,
        typer.Option(
            "--from",
            help="Replay after this time, s from the first frame; build the "
            "map with `crowdmap map ... --until` the same time.",
        ),
    ] = 0.0,
    track: Annotated[
        str,
        typer.Option(
            "--track",
            help="Pedestrian id to walk as the robot, or auto "
            "(whoever walks farthest after --from; a bag replays its own robot).",
        ),
    ] = "auto",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Also write the trajectories (time, truth, odometry, crowd) as CSV.",
            show_default=False,
        ),
    ] = None,
    presence: Annotated[
        bool,
        typer.Option(
            "--presence",
            metavar="",
            help="Also weigh each cell by how many movements per second the map recorded "
            "there (the flow model's presence ratio): for a map from a fixed camera that "
            "sees everyone in view, not from a robot's tracker.",
        ),
    ] = False,
    seed: SeedOpt = 0,
    as_json: JsonOpt = False,
) -> None:
    """Localize a robot from the crowd alone: a recorded walker's path, or a bag's own robot.

    A virtual robot walks a recorded pedestrian's path (--track), or a ROS 2 bag's robot is
    localized on its odometry and tracked people.
    """
    from crowdmap.experiments.replay import ReplayConfig, replay_bag, replay_localize

    bag = fmt.value == "rosbag"
    if not bag and (truth_topic is not None or start_pose is not None):
        raise InputError(f"{'--truth-topic' if truth_topic else '--start-pose'}: for a rosbag only")
    if bag and track != "auto":
        raise InputError("--track: a bag replays its own robot; leave --track auto")
    if track != "auto" and not track.isdigit():
        raise InputError(f"--track: expected a pedestrian id or auto, got {track!r}")
    if not start >= 0:
        raise InputError(f"--from: expected a time >= 0 s after the first frame, got {start:g}")
    pose = None if start_pose is None else parse_pose(start_pose, "--start-pose")
    if out is not None:
        check_writable(out, "--out")
    flow_map = FlowMap.load(map_path)
    config = ReplayConfig(presence=presence)
    if bag:
        from crowdmap.datasets.rosbag import read_rosbag

        recording = read_rosbag(data, people_topic, odometry_topic, truth_topic=truth_topic)
        if pose is None and not len(recording.truth):
            raise InputError(
                f"--start-pose: {data} has no truth topic (--truth-topic); give the robot's "
                "start pose in the map's frame"
            )
        first = float(recording.tracks.t.min())
        result = replay_bag(recording, flow_map, start + first, pose, config, seed=seed)
    else:
        tracks = read_tracks(data, fmt.value, frame_rate, people_topic, odometry_topic)
        track_id = None if track == "auto" else int(track)
        if track_id is not None and not np.any(tracks.id == track_id):
            raise InputError(f"--track: {data} has no pedestrian {track_id}")
        first = float(tracks.t.min())
        later = tracks.xy[tracks.t >= start + first]
        share = watched_share(flow_map, later)
        if len(later) and share < 0.5:
            typer.echo(
                f"note: {100 * share:.0f} % of {data}'s positions after --from are in cells "
                f"{map_path} has watched; is it a map of this place, in this frame? Off the "
                "map the crowd cannot correct the odometry",
                err=True,
            )
        result = replay_localize(tracks, flow_map, start + first, track_id, config, seed=seed)
    if out is not None:
        write_text(out, _trajectory_csv(result))
    duration = float(result.time[-1] - result.time[0])
    who = "the bag's robot" if result.track_id is None else f"track {result.track_id}"
    if result.truth is None:
        final = {m: getattr(result, m)[-1].tolist() for m in ("odometry", "crowd")}
        if as_json:
            typer.echo(json.dumps({"track": None, "duration": duration, "final_pose": final}))
            return
        typer.echo(f"{who}, {duration:.1f} s after t = {start:g} s (no truth: final poses)")
        for method, (x, y, yaw) in final.items():
            typer.echo(f"  {method:9s} x {x:.2f} m   y {y:.2f} m   yaw {np.rad2deg(yaw):.1f} deg")
        return
    errors = {method: result.errors(method) for method in ("odometry", "crowd")}
    if as_json:
        typer.echo(json.dumps({"track": result.track_id, "duration": duration, **errors}))
        return
    typer.echo(f"{who}, {duration:.1f} s after t = {start:g} s")
    for method, e in errors.items():
        typer.echo(
            f"  {method:9s} rmse {e['rmse']:.2f} m   mse {e['mse']:.2f} m²   "
            f"final {e['final_error']:.2f} m   heading {np.rad2deg(e['heading_error']):.1f} deg"
        )


def watched_share(flow_map: FlowMap, xy: np.ndarray) -> float:
    """Share of the points `xy` (N, 2), m, in cells `flow_map` watched
    (`FlowMap.watched`); NaN for no points."""
    if not len(xy):
        return float("nan")
    rows, cols, inside = flow_map.grid.cell_of(xy)
    return float(np.mean(inside & flow_map.watched[rows, cols]))


def _trajectory_csv(result: ReplayResult) -> str:
    """The replay's poses, one row per step (truth columns empty without truth)."""
    head = ["t"] + [f"{m}_{c}" for m in ("truth", "odometry", "crowd") for c in ("x", "y", "yaw")]
    rows = [",".join(head)]
    for k, t in enumerate(result.time):
        truth = ["", "", ""] if result.truth is None else [f"{v:.6f}" for v in result.truth[k]]
        rest = [f"{v:.6f}" for m in (result.odometry, result.crowd) for v in m[k]]
        rows.append(",".join([f"{t:.6f}", *truth, *rest]))
    return "\n".join(rows) + "\n"


def register(app: typer.Typer) -> None:
    """Add the commands to the main `app`."""
    app.command("map")(map_command)
    app.command("evaluate-map")(evaluate_map_command)
    app.command("replay-localize")(replay_localize_command)
