"""``report.md`` and its figures, generated from a results file alone.

Every number in the report is computed here from the episodes recorded in the results
file beside it (`crowdmap.experiments.store`); the paper's numbers are the constants
quoted from it (Table 1 only: the paper's Table 2 values are not transcribed in crowdmap,
so that column says so).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, cast

import numpy as np

from crowdmap._files import save_figure, write_text
from crowdmap.experiments.localization import METHODS, PAPER_MSE
from crowdmap.experiments.navigation import (
    CA_MIN_DURATION,
    CA_RELEASE,
    PAPER_TABLE2,
    plot_ca_actions,
    plot_success,
    plot_trajectories,
    summarize,
)
from crowdmap.experiments.store import ResultStore, StoredEpisode
from crowdmap.experiments.sweep import TASK_MAP, ReproduceConfig

_COLOURS = {"odometry": "0.5", "amcl": "tab:red", "crowd": "tab:blue", "fused": "tab:green"}


def write_report(
    store: ResultStore, config: ReproduceConfig, out: Path, quick: bool = False
) -> Path:
    """Write ``out/report.md`` and ``out/figures/*.png``; returns the report's path.

    With `quick` (``crowdmap reproduce --quick``) the title and every verdict say that the
    report comes from the short sweep.
    """
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    eps = store.episodes()
    ok = [e for e in eps if e.status == "ok"]
    errors = [e for e in eps if e.status == "error"]
    by_kind: dict[str, list[StoredEpisode]] = defaultdict(list)
    for e in ok:
        by_kind[e.kind].append(e)
    # each episode's wall time on its single-threaded worker: CPU time on an idle
    # machine, more when other work shares the cores
    worker = sum(e.wall_time for e in eps)
    title = "# crowdmap reproduction report"
    if quick:
        title += " (quick run: few seeds and short episodes, not the paper's evaluation)"
    lines = [
        title,
        "",
        f"Configuration `{config.hash}` (crowdmap {config.as_dict()['crowdmap_version']}); "
        f"results file `{store.path.name}`: {len(ok)} episodes ok, {len(errors)} failed, "
        f"{worker / 60:.1f} worker-minutes of episodes. Regenerate with the same `crowdmap "
        "reproduce` command (finished episodes are reused).",
        "",
    ]
    lines += _setup(config)
    # the task-route maps serve navigation; the mapping table scores the patrol maps
    lines += _mapping([e for e in by_kind["mapping"] if e.method != TASK_MAP], figures)
    table1 = _localization(by_kind["localization"], figures)
    lines += table1[0]
    table2 = _navigation(by_kind["navigation"], figures)
    lines += table2[0]
    lines += _replay(by_kind["replay"])
    lines += _conclusions(table1[1], table2[1], quick)
    if errors:
        lines += ["## Failed episodes", ""]
        for e in errors:
            first = (e.error or "").strip().splitlines()[0] if e.error else "unknown error"
            lines.append(f"- `{e.key}`: {first}")
        lines.append("")
    lines += ["## Configuration", "", "```json", json.dumps(config.as_dict(), indent=1), "```", ""]
    path = out / "report.md"
    write_text(path, "\n".join(lines))
    return path


def _setup(config: ReproduceConfig) -> list[str]:
    nav = config.navigation
    sens = nav.episode.sensors
    eng = nav.episode.engine
    return [
        "## Setup: the paper's and ours",
        "",
        "| | paper | crowdmap |",
        "|---|---|---|",
        "| simulator | Gazebo with Menge crowds, real time | navground 0.7 (C++ core), "
        f"{eng.dt:g} s steps, as fast as it computes |",
        f"| crowd model | Menge | ORCA pedestrians on routes (sensing "
        f"{eng.pedestrian_sensing_range:g} m, time horizon {eng.horizon:g} s, "
        f"safety margin {eng.safety_margin:g} m), "
        "stuck walkers replaced |",
        "| robot | differential drive | differential drive, "
        f"wheel axis {eng.wheel_axis:g} m, at most {eng.robot.max_angular_speed:g} rad/s, "
        f"{eng.robot.max_acceleration:g} m/s², {eng.robot.max_angular_acceleration:g} rad/s² |",
        f"| collision avoidance | learned policy | navground {eng.robot.behavior}, "
        f"sensing {eng.robot_sensing_range:g} m"
        + (
            f", time horizon {eng.robot.horizon:g} s"
            + (", effective centre" if eng.robot.effective_center else "")
            if eng.robot.behavior == "orca"
            else ""
        )
        + " |",
        f"| pedestrian tracking | yes | 360 degrees, {sens.perception_range:g} m, occluded, "
        f"{sens.position_noise:g} m noise, detection {sens.detection_probability:g} |",
        f"| lidar | yes | {eng.lidar_beams} beams, {eng.lidar_range:g} m, "
        f"{eng.lidar_noise:g} m noise (60 used by AMCL) |",
        f"| odometry noise | - | wheel level: scale std {sens.odometry.scale_std:g}, "
        f"wheel-base std {sens.odometry.wheel_base_std:g} (per run), random "
        f"k_L {sens.odometry.k_left:g} m, k_R {sens.odometry.k_right:g} m |",
        f"| mapping | - | {config.mapping.mapping_duration:g} s patrol, "
        f"{config.mapping.resolution:g} m cells, K-means + elbow |",
        f"| localization runs | 300 s, 500 particles | {config.localization_seeds} seeds x "
        f"{config.localization.duration:g} s, {config.localization.filter.n_particles} "
        "particles |",
        f"| navigation maps | - | {config.navigation_maps} per scene (mapping seeds "
        f"{_seed_range(config)}; the k-th run of task t on map (t + k) mod "
        f"{config.navigation_maps}), "
        f"{nav.mapping_duration:g} s per loop through the tasks, "
        f"loops of {', '.join(nav.mapping_planners)}"
        f"{', smoothed (neighbours lend modes)' if nav.borrow_neighbours else ''} |",
        f"| navigation runs | 50 per scene | {config.navigation_runs} per combination, "
        f"{nav.resolution:g} m planning cells, w_rc {nav.cost.w_rc:g}, "
        f"w_lc {nav.cost.w_lc:g}, c_min {nav.cost.c_min:g}, localizability penalty "
        f"{nav.cost.localizability_penalty:g} below {nav.cost.localizability_rate:g} "
        "movements/s (crowd localizer) |",
        "| #CA action | acceleration over t_traj = 0.5 s above 0.15 m/s² | the same, counted "
        "as runs of consecutive steps above the threshold |",
        "",
    ]


def _seed_range(config: ReproduceConfig) -> str:
    seeds = config.navigation_map_seeds
    first, last = seeds[0], seeds[-1]
    return f"{first}" if first == last else f"{first}-{last}"


def _mapping(eps: list[StoredEpisode], figures: Path) -> list[str]:
    if not eps:
        return []
    from matplotlib.figure import Figure

    from crowdmap.grid import Grid
    from crowdmap.plotting import plot_loss_heatmap

    lines = [
        "## Mapping quality",
        "",
        "q̂ and q over the ground-truth cells the robot mapped (`covered`), at the end of the "
        "mapping stage and averaged over the testing windows; coverage is the share of "
        "ground-truth cells with flow that the robot mapped.",
        "",
        "| scene | mapping q̂ | mapping q | coverage | testing q̂ | testing q | uninformed q |",
        "|---|---|---|---|---|---|---|",
    ]
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for e in eps:
        r = e.record
        lines.append(
            f"| {e.scene} | {r['mapping_q_hat_covered']:.3f} | {r['mapping_q_covered']:.3f} | "
            f"{r['mapping_coverage']:.3f} | {_fmt(r.get('testing_q_hat_covered'))} | "
            f"{_fmt(r.get('testing_q_covered'))} | {r['uninformed_q_covered']:.3f} |"
        )
        ax.plot(r["curve"]["t"], r["curve"]["q_hat_covered"], label=f"{e.scene} q̂ (covered)")
        ax.plot(r["curve"]["t"], r["curve"]["coverage"], ls="--", label=f"{e.scene} coverage")
        loss = np.array(r["loss"]["values"], dtype=np.float64)
        grid = Grid(tuple(r["loss"]["origin"]), r["loss"]["resolution"], loss.shape)
        # results files written before the mask was recorded draw unmapped cells as loss 1
        unmapped = r["loss"].get("unmapped")
        heat = plot_loss_heatmap(
            loss,
            grid,
            title=f"{e.scene}: map loss per cell",
            unmapped=None if unmapped is None else np.array(unmapped, dtype=bool),
        )
        save_figure(heat, figures / f"mapping_loss_{e.scene}.png", dpi=100)
    ax.set_xlabel("mapping time (s)")
    ax.set_ylabel("share")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("mapping stage: quality and coverage over time")
    save_figure(fig, figures / "mapping_curves.png", dpi=110)
    lines += ["", "![mapping curves](figures/mapping_curves.png)", ""]
    lines += [f"![{e.scene} loss](figures/mapping_loss_{e.scene}.png)" for e in eps]
    return [*lines, ""]


def _figure(value: float) -> str:
    """An MSE or its standard error, m²: three decimals, or two significant digits below
    0.01 (AMCL's errors are thousandths)."""
    if value >= 0.01 or value <= 0 or not math.isfinite(value):
        return f"{value:.3f}"
    return f"{value:.{1 - math.floor(math.log10(value))}f}"


def _localization(
    eps: list[StoredEpisode], figures: Path
) -> tuple[list[str], dict[str, dict[str, tuple[float, float, int]]]]:
    if not eps:
        return [], {}
    from matplotlib.figure import Figure

    scenes = sorted({e.scene for e in eps})
    table: dict[str, dict[str, tuple[float, float, int]]] = {}
    lines = [
        "## Table 1: localization",
        "",
        "Mean squared position error over each run (m²), mean ± standard error over seeds; "
        "the paper's value in brackets.",
        "",
        "| scene | seeds | " + " | ".join(METHODS) + " |",
        "|---|---|" + "---|" * len(METHODS),
    ]
    fig = Figure(figsize=(5 * len(scenes), 4), layout="constrained")
    for i, scene in enumerate(scenes):
        rows = [e.record for e in eps if e.scene == scene]
        table[scene] = {}
        cells = []
        for m in METHODS:
            mse = np.array([r[m]["mse"] for r in rows])
            sd = float(mse.std(ddof=1)) if len(mse) > 1 else 0.0
            table[scene][m] = (float(mse.mean()), sd, len(mse))
            paper = PAPER_MSE.get(scene, {}).get(m)
            ref = f" [{paper:.3f}]" if paper is not None else ""
            se = sd / math.sqrt(len(mse))
            cells.append(f"{_figure(float(mse.mean()))} ± {_figure(se)}{ref}")
        lines.append(f"| {scene} | {len(rows)} | " + " | ".join(cells) + " |")
        ax = fig.add_subplot(1, len(scenes), i + 1)
        n = min(len(r["time"]) for r in rows)
        for m in METHODS:
            err = np.array([r["error"][m][:n] for r in rows]).mean(axis=0)
            ax.plot(rows[0]["time"][:n], err, color=_COLOURS[m], label=m)
        ax.set_yscale("log")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("position error (m), mean over seeds")
        ax.set_title(scene)
        ax.legend(fontsize=7)
    save_figure(fig, figures / "localization_error.png", dpi=100)
    rmse = ["", "RMSE (m), mean over seeds:", "", "| scene | " + " | ".join(METHODS) + " |"]
    rmse.append("|---|" + "---|" * len(METHODS))
    for scene in scenes:
        rows = [e.record for e in eps if e.scene == scene]
        rmse.append(
            f"| {scene} | "
            + " | ".join(f"{np.mean([r[m]['rmse'] for r in rows]):.2f}" for m in METHODS)
            + " |"
        )
    lines += [*rmse, "", "![localization error](figures/localization_error.png)", ""]
    return lines, table


def _navigation(
    eps: list[StoredEpisode], figures: Path
) -> tuple[list[str], dict[str, dict[str, dict[str, Any]]]]:
    if not eps:
        return [], {}
    from crowdmap.sim.scene import load_scene

    scenes = sorted({e.scene for e in eps})
    out: dict[str, dict[str, dict[str, Any]]] = {}
    lines = [
        "## Table 2: navigation",
        "",
        "Success rate with its 95 % Wilson interval and #CA actions per run as mean (std) "
        "with the 95 % t interval of the mean (clipped at 0), beside the paper's (its "
        "Table 2; it has no true-pose row). Runs end at the goal, a collision "
        "(people/geometry), the timeout, or stuck (not 0.5 m moved in 30 s; 'off goal' "
        "when the robot stands where its estimate puts the goal but is more than the "
        "tolerance away from it, with the median true distance to the goal of those runs "
        "in parentheses); 'stopped' "
        "counts the runs in which the robot stopped to relocalize because its localizer was "
        "unsure, 'confirmed' those in which it asked its localizer for updates while its "
        "estimate put it within the goal tolerance (`LostRobot.confirm_arrival`). "
        "'By estimate' is the share of runs that ended at the goal as the robot saw "
        "it (success or off goal), without a collision: not the headline, but the robot's "
        "own view of its arrival.",
        "",
        "| scene | localizer/planner | runs | success | 95 % CI | paper | by estimate "
        "| #CA mean (std) | 95 % CI | paper #CA | collisions (people/geometry) | timeouts "
        "| stuck | off goal | stopped | confirmed | time to goal (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scene in scenes:
        records = [e.record for e in eps if e.scene == scene]
        summary = summarize(records)
        out[scene] = summary
        for key in sorted(summary):
            s = summary[key]
            # summarize's (low, high) intervals and means, in its plain dict
            lo, hi = cast("tuple[float, float]", s["success_ci"])
            clo, chi = cast("tuple[float, float]", s["ca_actions_ci"])
            paper = PAPER_TABLE2.get(scene, {}).get(key)
            paper_success = f"{paper[0]:.2f}" if paper else "-"
            paper_ca = f"{paper[1]:.1f} ({paper[2]:.1f})" if paper else "-"
            runs = cast(int, s["runs"])
            arrived = cast(float, s["success_rate"]) * runs + cast(int, s["stopped_off_goal"])
            lines.append(
                f"| {scene} | {key} | {runs} | {s['success_rate']:.2f} | "
                f"[{lo:.2f}, {hi:.2f}] | {paper_success} | {arrived / runs:.2f} | "
                f"{s['ca_actions_mean']:.1f} ({s['ca_actions_std']:.1f})"
                f" | {_interval(clo, chi)} | {paper_ca} | {s['collisions']} "
                f"({s['collisions_people']}/{s['collisions_geometry']}) | {s['timeouts']} | "
                f"{s['stuck']} | {_off_goal(s)} | {s['runs_with_stops']} | "
                f"{s['runs_confirming']} | "
                f"{_fmt(cast(float, s['time_to_goal_mean']), 1)} |"
            )
        fig = plot_trajectories(load_scene(scene), records)
        save_figure(fig, figures / f"navigation_trajectories_{scene}.png", dpi=100)
    save_figure(
        plot_success(out, "navigation success"), figures / "navigation_success.png", dpi=110
    )
    save_figure(
        plot_ca_actions(out, "collision-avoidance actions"), figures / "ca_actions.png", dpi=110
    )
    lines += _ca_table(
        out,
        "ca_per_100m",
        "#CA actions per 100 m driven (mean with its 95 % t interval): the paper counts "
        "actions per run, and the flow planners' paths are longer than the shortest ones.",
    )
    lines += _ca_table(
        out,
        "ca_sustained",
        f"#CA actions per run by a second detector (mean with its 95 % t interval): an "
        f"action lasts until the acceleration falls below {CA_RELEASE:g} m/s² (hysteresis "
        f"below the paper's 0.15) and counts if it lasts {CA_MIN_DURATION:g} s, so an "
        f"acceleration hovering at the threshold is one action. The paper's count above "
        f"stays the headline.",
    )
    lines += _by_map_and_task(eps)
    lines += ["", "![navigation success](figures/navigation_success.png)", ""]
    lines += ["![#CA actions](figures/ca_actions.png)", ""]
    lines += [f"![{s} trajectories](figures/navigation_trajectories_{s}.png)" for s in scenes]
    return [*lines, ""], out


def _off_goal(s: dict[str, Any]) -> str:
    """The runs stopped off goal, with their median distance to the goal when known."""
    n, median = s["stopped_off_goal"], float(s["off_goal_distance_median"])
    return f"{n} ({median:.2f} m)" if n and math.isfinite(median) else str(n)


def _ca_table(table2: dict[str, dict[str, dict[str, Any]]], field: str, title: str) -> list[str]:
    """A #CA measure of `summarize` (``<field>_mean`` with ``<field>_ci``), a row per
    scene and localizer, a column per planner (mean with its 95 % t interval)."""
    planners = sorted({k.split("/")[1] for rows in table2.values() for k in rows})
    lines = [
        "",
        title,
        "",
        "| scene | localizer | " + " | ".join(planners) + " |",
        "|---|---|" + "---|" * len(planners),
    ]
    for scene, rows in sorted(table2.items()):
        for loc in sorted({k.split("/")[0] for k in rows}):
            cells = []
            for planner in planners:
                s = rows.get(f"{loc}/{planner}")
                if s is None:
                    cells.append("-")
                    continue
                lo, hi = cast("tuple[float, float]", s[f"{field}_ci"])
                cells.append(f"{_fmt(cast(float, s[f'{field}_mean']), 1)} {_interval(lo, hi)}")
            lines.append(f"| {scene} | {loc} | " + " | ".join(cells) + " |")
    return lines


def _by_map_and_task(eps: list[StoredEpisode]) -> list[str]:
    """Successes per navigation map (runs' ``map_seed``) and per task, when a scene has
    several."""
    return _successes_by(
        eps,
        "map_seed",
        "map",
        "Successes / runs per navigation map (mapping seed): how much the one map a robot "
        "builds decides a cell.",
    ) + _successes_by(
        eps,
        "task",
        "task",
        "Successes / runs per task (the scene's start and goal pairs, from 0).",
    )


def _successes_by(eps: list[StoredEpisode], field: str, label: str, title: str) -> list[str]:
    """A table of each cell's successes / runs per value of the records' `field`, when
    some scene has more than one value."""
    cells: dict[tuple[str, str], dict[int, list[bool]]] = defaultdict(lambda: defaultdict(list))
    for e in eps:
        if field in e.record:
            cells[(e.scene, e.method)][e.record[field]].append(bool(e.record["success"]))
    values = sorted({v for runs in cells.values() for v in runs})
    if not any(len(runs) > 1 for runs in cells.values()):
        return []
    lines = [
        "",
        title,
        "",
        "| scene | localizer/planner | " + " | ".join(f"{label} {v}" for v in values) + " |",
        "|---|---|" + "---|" * len(values),
    ]
    for (scene, method), runs in sorted(cells.items()):
        row = " | ".join(f"{sum(runs[v])}/{len(runs[v])}" if v in runs else "-" for v in values)
        lines.append(f"| {scene} | {method} | {row} |")
    return lines


def _replay(eps: list[StoredEpisode]) -> list[str]:
    if not eps:
        return []
    lines = [
        "## Real recordings",
        "",
        "Map from the first 60 % of each recording, scored on the rest (held-out q̂, q); then "
        "a recorded pedestrian replayed as a robot from the split on, localized by noisy "
        "odometry alone and by CrowdLocalizer on that map.",
        "",
        "| recording | people | duration (s) | held-out q̂ | q | coverage | track | "
        "odometry RMSE (m) | crowd RMSE (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for e in eps:
        r = e.record
        h = r["held_out"]
        lines.append(
            f"| {e.scene} | {r['pedestrians']} | {r['duration']:.0f} | {h['q_hat']:.3f} | "
            f"{h['q']:.3f} | {h['coverage']:.3f} | {r['track']} | "
            f"{r['odometry']['rmse']:.2f} | {r['crowd']['rmse']:.2f} |"
        )
    return [*lines, ""]


def _conclusions(
    table1: dict[str, dict[str, tuple[float, float, int]]],
    table2: dict[str, dict[str, dict[str, Any]]],
    quick: bool = False,
) -> list[str]:
    """Verdicts on the paper's claims. A comparison is called only where it is clear: two
    MSEs whose difference exceeds 1.96 times its standard error (over seeds), success
    rates whose Wilson intervals do not overlap, #CA means whose t intervals do not
    overlap; otherwise it is "undecided"."""
    tag = "(quick run) " if quick else ""
    lines = ["## Where we agree and disagree with the paper", ""]
    if quick:
        lines += [
            "These verdicts come from the quick run's few seeds and runs; most comparisons "
            "are undecided at that size. Run `crowdmap reproduce` for the real ones.",
            "",
        ]
    for scene, row in sorted(table1.items()):
        crowd, odo, amcl = row["crowd"], row["odometry"], row["amcl"]
        lines.append(
            f"- {tag}{scene}, *CrowdLocalizer beats odometry*: "
            f"{_mse_verdict(crowd, odo)} (MSE {crowd[0]:.3f} vs {odo[0]:.3f} m²); "
            f"*beats AMCL*: {_mse_verdict(crowd, amcl, yes='yes', no='no')} "
            f"({crowd[0]:.3f} vs {amcl[0]:.3f})."
        )
    if len(table1) > 1:
        amcl_mse = {s: r["amcl"][0] for s, r in table1.items()}
        worst = max(amcl_mse, key=lambda s: amcl_mse[s])
        others = [table1[s]["amcl"] for s in table1 if s != worst]
        clear = all(_mse_verdict(table1[worst]["amcl"], o) == "disagree" for o in others)
        verdict = ("agree" if worst == "fountain" else "disagree") if clear else "undecided"
        lines.append(
            f"- {tag}*AMCL degrades in the densest scene (fountain)*: {verdict} (AMCL is "
            f"worst in {worst}{'' if clear else ', within the seeds spread of another scene'})."
        )
    for scene, summary in sorted(table2.items()):
        for loc in sorted({k.split("/")[0] for k in summary}):
            rows = {k.split("/")[1]: v for k, v in summary.items() if k.startswith(loc + "/")}
            if "crowdplanner" not in rows or len(rows) < 2:
                continue
            cp = rows.pop("crowdplanner")
            best_s = max(rows, key=lambda p: rows[p]["success_rate"])
            best_ca = min(rows, key=lambda p: rows[p]["ca_actions_mean"])
            other_s, other_ca = rows[best_s], rows[best_ca]
            lines.append(
                f"- {tag}{scene}, {loc}: *CrowdPlanner succeeds most*: "
                f"{_interval_verdict(cp['success_ci'], other_s['success_ci'], True)} "
                f"(CrowdPlanner {cp['success_rate']:.2f}, best other {best_s} "
                f"{other_s['success_rate']:.2f}); *fewest #CA actions*: "
                f"{_interval_verdict(cp['ca_actions_ci'], other_ca['ca_actions_ci'], False)} "
                f"(CrowdPlanner {cp['ca_actions_mean']:.1f}, fewest other {best_ca} "
                f"{other_ca['ca_actions_mean']:.1f})."
            )
    if len(lines) == 2:
        lines.append("- (no localization or navigation results in this file)")
    return [*lines, ""]


def _mse_verdict(
    ours: tuple[float, float, int],
    other: tuple[float, float, int],
    yes: str = "agree",
    no: str = "disagree",
) -> str:
    """`yes` if our mean MSE is lower than the other's by more than 1.96 standard errors
    of the difference, `no` if higher by as much, else ``undecided``."""
    se = math.sqrt(ours[1] ** 2 / max(ours[2], 1) + other[1] ** 2 / max(other[2], 1))
    if ours[2] < 2 or other[2] < 2 or abs(ours[0] - other[0]) <= 1.96 * se:
        return "undecided"
    return yes if ours[0] < other[0] else no


def _interval_verdict(ours: tuple[float, float], other: tuple[float, float], higher: bool) -> str:
    """``agree`` if CrowdPlanner's interval lies wholly on the better side of the other's,
    ``disagree`` if wholly on the worse side, else ``undecided``."""
    if not all(math.isfinite(v) for v in (*ours, *other)):
        return "undecided"
    if ours[0] > other[1]:
        return "agree" if higher else "disagree"
    if ours[1] < other[0]:
        return "disagree" if higher else "agree"
    return "undecided"


def _fmt(value: float | None, digits: int = 3) -> str:
    if value is None or not math.isfinite(float(value)):
        return "-"
    return f"{float(value):.{digits}f}"


def _interval(lo: float, hi: float) -> str:
    return "-" if not math.isfinite(lo) else f"[{lo:.1f}, {hi:.1f}]"
