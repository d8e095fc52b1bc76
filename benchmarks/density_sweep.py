"""Localization error against crowd density: the paper's claim, tested in the fountain.

Run from the repository root::

    python benchmarks/density_sweep.py [--seeds 10] [--duration 300] [--out density_sweep]

The paper claims that as the crowd grows AMCL's error grows (people hide the walls) while
CrowdLocalizer's stays flat or falls (more people, more flow to match), so that the two
together serve every density. For each density the fountain's crowd is scaled to it
(`Scene.with_density`, every group keeping its share), a mapping run at that density as
long as Table 1's (`LocalizationConfig.mapping_duration`, 600 s; seed 1000) builds the
robot's flow map, and the localization experiment runs for seeds 0..N-1 with all four
localizers. Prints the MSE (m², mean ± standard error over seeds)
per method and density, and writes ``error_vs_density.png`` and ``result.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from crowdmap.experiments.localization import (
    METHODS,
    LocalizationConfig,
    run_localization,
)
from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.sim.scene import load_scene

DENSITIES = (0.03, 0.065, 0.13)  # people per m²; the paper's fountain has 0.13


def main() -> None:
    """Run the sweep, print the table, write the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--duration", type=float, default=300.0, help="s per run")
    parser.add_argument("--out", type=Path, default=Path("density_sweep"))
    args = parser.parse_args()
    config = LocalizationConfig(duration=args.duration)
    base = load_scene("fountain")
    table: dict[str, dict[str, list[float]]] = {m: {} for m in METHODS}
    for density in DENSITIES:
        scene = base.with_density(density)
        mapping = MappingConfig(mapping_duration=config.mapping_duration, testing_windows=0)
        flow_map = run_mapping(scene, 1000, mapping).robot_map
        runs = [run_localization(scene, s, config, flow_map) for s in range(args.seeds)]
        for method in METHODS:
            table[method][f"{density:g}"] = [r.errors(method)["mse"] for r in runs]
        cells = "  ".join(
            f"{m} {np.mean(table[m][f'{density:g}']):8.3f} ± {_sem(table[m][f'{density:g}']):.3f}"
            for m in METHODS
        )
        print(f"{scene.n_pedestrians:4d} people ({density:g}/m²): {cells}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "result.json").write_text(
        json.dumps({"seeds": args.seeds, "duration": args.duration, "mse": table}, indent=2)
    )
    _figure(table, args.out / "error_vs_density.png", args.seeds)
    print(f"{args.out}: error_vs_density.png, result.json")


def _sem(values: list[float]) -> float:
    return float(np.std(values, ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0


def _figure(table: dict[str, dict[str, list[float]]], path: Path, seeds: int) -> None:
    from matplotlib.figure import Figure

    colours = {"odometry": "0.5", "amcl": "tab:red", "crowd": "tab:blue", "fused": "tab:green"}
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for method in METHODS:
        mean = [np.mean(table[method][f"{d:g}"]) for d in DENSITIES]
        sem = [_sem(table[method][f"{d:g}"]) for d in DENSITIES]
        ax.errorbar(
            DENSITIES, mean, yerr=sem, fmt="o-", capsize=3, color=colours[method], label=method
        )
    ax.set_xlabel("crowd density (people / m²)")
    ax.set_ylabel(f"MSE (m²), mean ± s.e. of {seeds} seeds")
    ax.set_yscale("log")
    ax.set_xticks(DENSITIES)
    ax.legend(fontsize=8)
    ax.set_title("fountain: localization error against crowd density")
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
