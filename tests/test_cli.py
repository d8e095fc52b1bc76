"""The crowdmap command: runs as a user would, through its real entry point."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _cli import crowdmap
from crowdmap import FlowMap


def test_help_explains_options_with_units():
    out = crowdmap("map", "--help").stdout
    for option, unit in [("--resolution", "m."), ("--dt", "s."), ("--min-speed", "m/s")]:
        assert option in out and unit in out
    assert "evaluate-map" in crowdmap("--help").stdout
    # a flag takes no value, so its help shows none; every default is spelled out
    json_line = next(
        line for line in crowdmap("evaluate-map", "-h").stdout.splitlines() if "--json" in line
    )
    assert "<bool>" not in json_line
    reproduce = " ".join(crowdmap("reproduce", "-h").stdout.replace("│", " ").split())
    assert "(default: one per CPU)" in reproduce and "(default: all of them)" in reproduce


def test_map_without_data_uses_the_synthetic_corridor(tmp_path):
    result = crowdmap("map", "--out", "m.npz", "--plot", "m.png", "--ros", "m.pgm", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "synthetic two-lane corridor" in result.stdout
    flow_map = FlowMap.load(tmp_path / "m.npz")
    assert np.sum(flow_map.n_modes > 0) > 40
    assert (tmp_path / "m.png").stat().st_size > 10_000
    assert (tmp_path / "m.pgm").is_file() and (tmp_path / "m.yaml").is_file()


def test_map_and_evaluate_on_a_real_recording(tmp_path, eth_ucy_scene: Callable[[str], Path]):
    folder = eth_ucy_scene("zara01").parent
    made = crowdmap(
        "map", folder, "--until", "216", "--out", tmp_path / "z.npz", "--plot", tmp_path / "z.png"
    )
    assert made.returncode == 0, made.stderr
    result = crowdmap("evaluate-map", tmp_path / "z.npz", folder, "--from", "216", "--json")
    assert result.returncode == 0, result.stderr
    scores = json.loads(result.stdout)
    for key in ("q_hat", "q", "coverage", "n_observations", "mean_directions", "n_slow"):
        assert key in scores
    assert 0.5 < scores["q"] < scores["q_hat"] <= 1.0
    assert scores["n_observations"] > 500
    meta = FlowMap.load(tmp_path / "z.npz").meta
    assert meta["sources"] == [str(folder / "obsmat.txt")]


def test_replay_localize_notes_a_map_of_another_place_and_refuses_a_negative_from(
    tmp_path, eth_ucy_scene: Callable[[str], Path]
):
    zara01, hotel = eth_ucy_scene("zara01").parent, eth_ucy_scene("hotel").parent
    for folder, name in ((zara01, "z.npz"), (hotel, "h.npz")):
        made = crowdmap("map", folder, "--until", "216", "--out", tmp_path / name)
        assert made.returncode == 0, made.stderr
    own = crowdmap("replay-localize", zara01, "--map", tmp_path / "z.npz", "--from", "216")
    assert own.returncode == 0, own.stderr
    assert "note:" not in own.stderr
    # the camera's map can also weigh cells by how busy they were: another estimate
    args = ("replay-localize", zara01, "--map", tmp_path / "z.npz", "--from", "216", "--json")
    plain, counted = crowdmap(*args), crowdmap(*args, "--presence")
    assert plain.returncode == counted.returncode == 0, counted.stderr
    rmse = [json.loads(r.stdout)["crowd"]["rmse"] for r in (plain, counted)]
    assert np.isfinite(rmse).all() and rmse[0] != rmse[1]
    other = crowdmap("replay-localize", zara01, "--map", tmp_path / "h.npz", "--from", "216")
    assert other.returncode == 0, other.stderr
    note = other.stderr.strip().splitlines()
    assert len(note) == 1 and note[0].startswith("note: 0 % of") and "this place" in note[0]
    bad = crowdmap("replay-localize", zara01, "--map", tmp_path / "z.npz", "--from", "-5")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip() == (
        "crowdmap: error: --from: expected a time >= 0 s after the first frame, got -5"
    )


@pytest.mark.parametrize(
    ("content", "args", "expected"),
    [
        ("1 2 3\n", (), ":1: expected 8 columns"),
        ("", (), "no data rows"),
        ("1 1 0 0\n", ("--format", "fidxy"), "frame rate"),
        ("1 1 nan 0 0 0 0 0\n", (), ":1: expected finite numbers"),
        ("10 1 0 0 0 0 0 0\n0 1 1 0 0 0 0 0\n", (), ":2: time goes backwards"),
    ],
)
def test_bad_input_is_one_line_without_traceback(tmp_path, content, args, expected):
    data = tmp_path / "data.txt"
    data.write_text(content)
    result = crowdmap("map", data, "--out", tmp_path / "m.npz", *args)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and str(data) in lines[0]


def test_bad_options_and_missing_files_are_user_errors(tmp_path):
    for args in [
        ("map", "--resolution", "-1", "--out", tmp_path / "m.npz"),
        ("map", tmp_path / "missing.txt"),
        ("evaluate-map", tmp_path / "missing.npz", tmp_path),
        ("map", "--format", "csv"),
    ]:
        result = crowdmap(*args)
        assert result.returncode == 2, args
        assert "Traceback" not in result.stderr, args


@pytest.mark.slow
def test_experiment_localization_json_keys(tmp_path):
    res = crowdmap(
        "experiment",
        "localization",
        "fountain",
        "--seeds",
        "2",
        "--duration",
        "5",
        "--mapping-duration",
        "20",
        "--out",
        tmp_path,
        "--json",
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out) == {"odometry", "amcl", "crowd", "fused"}
    for method in out.values():
        assert {"mse", "rmse", "final_error"} <= set(method)
        assert method["mse"] >= 0 and method["final_error"] >= 0
    assert out["odometry"]["rmse"] < 0.5  # 5 s of calibrated odometry drifts centimetres
    for name in ("trajectories.png", "error_vs_time.png", "error_vs_people.png", "result.json"):
        assert (tmp_path / name).exists()


@pytest.mark.slow
def test_version_and_short_help():
    import crowdmap as package

    for flag in ("--version", "-V"):
        res = crowdmap(flag)
        assert res.returncode == 0 and res.stdout.strip() == f"crowdmap {package.__version__}"
    res = crowdmap("-h")
    assert res.returncode == 0 and "Usage:" in res.stdout and "COMMAND" in res.stdout
    res = crowdmap("map", "-h")
    assert res.returncode == 0 and "--resolution" in res.stdout


def test_the_citation_file_cites_this_version():
    """The version is set once, in Cargo.toml (pyproject reads it); CITATION.cff, which
    cannot read it, must say the same."""
    import crowdmap as package

    citation = (Path(__file__).parents[1] / "CITATION.cff").read_text()
    versions = [
        line.split(":", 1)[1].strip()
        for line in citation.splitlines()
        if line.startswith("version:")
    ]
    assert versions == [package.__version__]


def test_ctrl_c_exits_130_without_a_traceback(monkeypatch, capsys):
    import crowdmap.cli as cli

    def interrupted(**kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "app", interrupted)
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 130
    assert capsys.readouterr().err.strip() == "crowdmap: interrupted"


def test_the_localization_package_exports_its_building_blocks():
    from crowdmap.localization import FilterConfig, ParticleFilter, make_localizer

    loc = make_localizer("odometry", np.zeros(3), FilterConfig())
    assert ParticleFilter(10, (0.0,) * 4).n_particles == 10 and loc.estimate.pose.shape == (3,)


@pytest.mark.slow
def test_usage_errors_are_one_line_naming_the_option():
    for args, start in (
        (["map", "--max-clusters", "0"], "--max-clusters: input should be greater"),
        (["map", "--format", "nope"], "--format: 'nope' is not one of"),
        (["map", "--bogus"], "No such option: --bogus"),
        (
            ["plan", "--map", "m.npz", "--start", "1,1", "--goal", "2,2", "--planner", "x"],
            "--planner: 'x' is not one of",
        ),
        # the library's parameter names become the options the user gave
        (["map", "--resolution", "-1"], "--resolution: expected a positive number"),
        (["map", "--dt=0"], "--dt: expected a positive number"),
        (["simulate", "--scene-file", "nosuch.yaml"], "--scene-file: nosuch.yaml: no such file"),
        (["reproduce", "--out", "r", "--data", "no/such/recording"], "--data: "),
        (["reproduce", "--out", "r", "--mapping-planners", "dijkstra"], "--mapping-planners: "),
        (
            ["experiment", "navigation", "fountain", "--mapping-planners", ""],
            "--mapping-planners: ",
        ),
        (["simulate", "fountain", "--video", "run.txt"], "--video run.txt: expected a .gif"),
        (["map", "--plot", "m.xyz"], "--plot m.xyz: cannot write a figure"),
    ):
        res = crowdmap(*args)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith(f"crowdmap: error: {start}"), res.stderr
        assert "Warning" not in res.stderr
    plan_help = crowdmap("plan", "-h").stdout
    assert "<astar-shortest|" in plan_help and "<admissible|paper>" in plan_help  # choices shown
    res = crowdmap("map", "--out", Path(__file__).parent)  # a folder, not a file
    assert res.returncode == 2 and "is a folder; expected a file name" in res.stderr


@pytest.mark.slow
def test_outputs_are_checked_before_any_work(tmp_path):
    """An output that cannot be written fails at once, naming its option, and leaves
    the other outputs alone (a run file is not replaced before its video fails)."""
    existing = tmp_path / "run.npz"
    existing.write_text("keep")
    blocked = existing / "sub"  # under a file: cannot be created
    for args, option in (
        (["simulate", "fountain", "--out", existing, "--video", blocked / "x.gif"], "--video"),
        (["simulate", "fountain", "--out", blocked / "run.npz"], "--out"),
        (["map", "--out", blocked / "m.npz"], "--out"),
        (["map", "--out", tmp_path / "m.npz", "--plot", blocked / "m.png"], "--plot"),
        (["show-scene", "fountain", "--out", blocked / "s.png"], "--out"),
        (["experiment", "navigation", "fountain", "--out", existing], "--out"),
        (["experiment", "mapping", "fountain", "--out", blocked], "--out"),
        (["reproduce", "--quick", "--out", blocked], "--out"),
    ):
        res = crowdmap(*args, cwd=tmp_path)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, (args, res.stderr)
        assert res.stderr.startswith(f"crowdmap: error: {option} "), res.stderr
    assert existing.read_text() == "keep"
    assert not (tmp_path / "m.npz").exists()


def test_two_outputs_of_one_command_never_share_a_file(tmp_path):
    """Writing the CLiFF-map over the flow map (or any output over another) is refused
    before any work, naming both options."""
    for args, message in (
        (["map", "--out", "m.npz", "--cliff", "m.npz"], "--cliff m.npz: --out writes"),
        (["map", "--out", "m", "--cliff", "m.npz"], "--cliff m.npz: --out writes"),
        (
            ["map", "--out", "m.npz", "--cliff", "r.yaml", "--ros", "r.pgm"],
            "--ros r.yaml: --cliff writes",
        ),
    ):
        res = crowdmap(*args, cwd=tmp_path)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, (args, res.stderr)
        assert res.stderr.startswith(f"crowdmap: error: {message} this file too"), res.stderr
    assert list(tmp_path.iterdir()) == []


def test_what_the_readme_commands_write_is_ignored_by_git():
    """Running the README's commands in a clone leaves no untracked file behind."""
    import re
    import shutil
    import subprocess

    root = Path(__file__).parents[1]
    if shutil.which("git") is None or not (root / ".git").exists():
        pytest.skip("needs git and a git checkout")
    commands = [
        line.strip()
        for line in (root / "README.md").read_text().splitlines()
        if line.startswith("    ") and "crowdmap " in line
    ]
    outputs = {
        m.group(2) for c in commands for m in re.finditer(r"--(out|plot|video|ros)[ =]([^ `)]+)", c)
    }
    assert {"reproduce", "flowmap.npz", "run.gif"} <= outputs  # the parse found them
    for path in sorted(outputs):
        # a name without a suffix is an output folder (git matches /name/ only on folders)
        name = path if Path(path).suffix or path.endswith("/") else path + "/"
        ignored = subprocess.run(["git", "check-ignore", "-q", name], cwd=root, check=False)
        assert ignored.returncode == 0, f"{path} is written by a README command but not ignored"


def test_reproduce_reads_its_recordings_before_the_sweep_starts(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("not a recording\n")
    res = crowdmap("reproduce", "--quick", "--out", tmp_path / "r", "--data", bad)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith(f"crowdmap: error: --data: {bad}:1: expected 8 columns")
    assert not (tmp_path / "r").exists()
