"""The binary wheel: built with maturin, installed where there is no Rust toolchain, run.

A user without cargo installs crowdmap from its abi3 wheel; this builds that wheel from the
checkout, installs it (and nothing else, from no index) into a fresh virtual environment
that sees the already installed dependencies, takes every folder holding ``cargo`` off
PATH, and runs the command line from the wheel: a map of the synthetic corridor (the
Rust K-means) and a plan on it (the Rust A*).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from crowdmap import FlowMap

REPO = Path(__file__).resolve().parents[1]


def _run(args: list[str], env: dict[str, str] | None = None, cwd: Path | None = None) -> str:
    res = subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=900)
    assert res.returncode == 0, f"{' '.join(args)}\n{res.stdout}\n{res.stderr}"
    return res.stdout


@pytest.mark.slow
def test_the_abi3_wheel_installs_and_runs_without_cargo(tmp_path: Path) -> None:
    if shutil.which("maturin") is None or shutil.which("cargo") is None:
        pytest.skip("building the wheel needs maturin and cargo (pip install -e '.[dev]')")
    wheels = tmp_path / "wheels"
    _run(["maturin", "build", "--release", "--quiet", "--out", str(wheels)], cwd=REPO)
    (wheel,) = wheels.glob("crowdmap-*.whl")
    assert "-abi3-" in wheel.name  # one wheel for every CPython >= 3.11

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)])
    python = str(venv / "bin" / "python")
    _run([python, "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)])

    no_cargo = [d for d in os.environ.get("PATH", "").split(os.pathsep) if d]
    no_cargo = [d for d in no_cargo if not (Path(d) / "cargo").exists()]
    path = os.pathsep.join([str(venv / "bin"), *no_cargo])
    assert shutil.which("cargo", path=path) is None
    env = {**os.environ, "PATH": path}
    env.pop("PYTHONPATH", None)
    code = "import crowdmap, crowdmap._core as c; print(crowdmap.__file__, c.__file__)"
    where = _run([python, "-c", code], env=env, cwd=tmp_path).split()
    assert all(Path(p).is_relative_to(venv) for p in where), where  # not the checkout's

    crowdmap = str(venv / "bin" / "crowdmap")
    assert _run([crowdmap, "--version"], env=env).startswith("crowdmap ")
    _run([crowdmap, "map", "--out", "m.npz"], env=env, cwd=tmp_path)
    flow_map = FlowMap.load(tmp_path / "m.npz")
    rows, cols = np.nonzero(flow_map.n_modes > 0)
    ends = [np.argmin(cols), np.argmax(cols)]  # the corridor's two ends
    centers = flow_map.grid.cell_centers()[rows[ends], cols[ends]]
    start, goal = (",".join(f"{v:g}" for v in p) for p in centers)
    out = _run(
        [crowdmap, "plan", "--map", "m.npz", "--start", start, "--goal", goal, "--json"],
        env=env,
        cwd=tmp_path,
    )
    plan = json.loads(out)
    assert plan["found"] and plan["length"] >= np.linalg.norm(centers[1] - centers[0]) - 1e-9
