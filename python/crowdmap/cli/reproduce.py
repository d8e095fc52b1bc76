"""``crowdmap reproduce``: the whole evaluation in one command."""

from __future__ import annotations

import time
from dataclasses import replace
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from crowdmap.cli._common import (
    DEFAULT_BORROW_NEIGHBOURS,
    DEFAULT_MAPPING_PLANNERS,
    BorrowNeighboursOpt,
    MappingPlannersOpt,
    parse_names,
)
from crowdmap.errors import InputError


class Backend(StrEnum):
    """Where the episodes run."""

    local = "local"
    ray = "ray"


def reproduce_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for report.md, figures, results.")],
    quick: Annotated[
        bool,
        typer.Option("--quick", metavar="", help="Few seeds and runs, short episodes (minutes)."),
    ] = False,
    backend: Annotated[
        Backend, typer.Option("--backend", help="local (process pool) or ray (cluster).")
    ] = Backend.local,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers", help="Parallel episodes (default: one per CPU).", show_default=False
        ),
    ] = None,
    scenes: Annotated[
        str | None,
        typer.Option(
            "--scenes",
            help="Comma-separated built-in scenes (default: all of them).",
            show_default=False,
        ),
    ] = None,
    data: Annotated[
        list[Path] | None,
        typer.Option(
            "--data",
            help="A recording (ETH/UCY folder or obsmat.txt) for the real-crowd results; "
            "repeat for more.",
            show_default=False,
        ),
    ] = None,
    mapping_planners: MappingPlannersOpt = DEFAULT_MAPPING_PLANNERS,
    navigation_maps: Annotated[
        int | None,
        typer.Option(
            "--navigation-maps",
            help="Navigation maps per scene, each from its own mapping run; the k-th run "
            "of task t drives on map (t + k) mod N (default 3, 2 with --quick).",
            show_default=False,
        ),
    ] = None,
    borrow_neighbours: BorrowNeighboursOpt = DEFAULT_BORROW_NEIGHBOURS,
    force: Annotated[
        bool,
        typer.Option("--force", metavar="", help="Replace results of a different configuration."),
    ] = False,
) -> None:
    """Run the mapping, localization and navigation experiments and write DIR/report.md.

    Rerunning the same command resumes an interrupted run: finished episodes are kept.
    """
    from crowdmap._files import check_writable
    from crowdmap.experiments.report import write_report
    from crowdmap.experiments.runner import run_sweep
    from crowdmap.experiments.sweep import QUICK, ReproduceConfig
    from crowdmap.planning.planners import PLANNERS
    from crowdmap.sim.scene import builtin_scenes

    if workers is not None and workers < 1:
        raise InputError(f"--workers: expected at least 1, got {workers}")
    if navigation_maps is not None and navigation_maps < 1:
        raise InputError(f"--navigation-maps: expected at least 1, got {navigation_maps}")
    check_writable(out, "--out", folder=True)
    config = QUICK if quick else ReproduceConfig()
    if scenes is not None:
        names = tuple(s.strip() for s in scenes.split(",") if s.strip())
        bad = [s for s in names if s not in builtin_scenes()]
        if bad or not names:
            raise InputError(
                f"--scenes: expected a comma-separated list of {', '.join(builtin_scenes())}, "
                f"got {scenes!r}"
            )
        config = replace(config, scenes=names)
    planners = parse_names(mapping_planners, PLANNERS, "--mapping-planners")
    navigation = replace(
        config.navigation, mapping_planners=planners, borrow_neighbours=borrow_neighbours
    )
    config = replace(config, navigation=navigation)
    if navigation_maps is not None:
        config = replace(config, navigation_maps=navigation_maps)
    if data:
        from crowdmap.datasets import read_tracks

        for p in data:
            if not p.exists():
                raise InputError(f"--data: {p} does not exist")
            # read once now (a second or less), so a bad file fails before the sweep starts
            try:
                read_tracks(p)
            except InputError as exc:
                raise InputError(f"--data: {exc}") from None
        config = replace(config, data=tuple(str(p.resolve()) for p in data))
    start = time.monotonic()
    store = run_sweep(
        config, out, backend.value, workers, force, progress=lambda line: typer.echo(line, err=True)
    )
    report = write_report(store, config, out, quick=quick)
    store.close()
    typer.echo(f"{report} ({(time.monotonic() - start) / 60:.1f} min)")


def register(app: typer.Typer) -> None:
    """Add the command to the main `app`."""
    app.command("reproduce")(reproduce_command)
