"""Scene files: the built-in scenes and every kind of bad scene file."""

from __future__ import annotations

import textwrap

import pytest
import yaml
from crowdmap import InputError
from crowdmap.sim.scene import builtin_scenes, load_scene, parse_scene

MINIMAL = """
name: tiny
bounds: [0, 0, 20, 10]
walls:
  - [[0, 0], [20, 0]]
obstacles:
  - {name: box, polygon: [[8, 4], [12, 4], [12, 6], [8, 6], [8, 4]]}
pedestrians:
  - name: loopers
    count: 10
    route:
      loop: [[2, 2], [18, 2], [18, 8], [2, 8]]
      width: 1
  - name: crossers
    density: 0.05
    route:
      sources: [{center: [1.5, 5], size: [1, 2]}]
      sinks: [{center: [18.5, 5], size: [1, 2]}]
      via: [[10, 2.5]]
robot:
  starts: [[3, 5, 0]]
  tasks: [{start: [3, 5, 0], goal: [17, 5]}]
"""


def edit(change) -> str:
    """MINIMAL with `change(dict)` applied, as YAML."""
    raw = yaml.safe_load(MINIMAL)
    change(raw)
    return yaml.safe_dump(raw)


def test_builtin_scenes_have_the_paper_sizes_and_densities():
    assert builtin_scenes() == ["canteen", "conference", "fountain"]
    expected = {  # name: (width, height, density, people)
        "fountain": (50, 50, 0.130, 325),
        "conference": (100, 50, 0.045, 225),
        "canteen": (100, 25, 0.081, 203),
    }
    for name, (w, h, density, people) in expected.items():
        scene = load_scene(name)
        x0, y0, x1, y1 = scene.bounds
        assert (x1 - x0, y1 - y0) == (w, h)
        assert scene.n_pedestrians == people
        assert scene.density == pytest.approx(density, rel=0.01)
        assert scene.obstacles, "a lidar needs landmarks"


def test_a_key_given_twice_is_refused_with_its_line():
    """PyYAML keeps the last of two equal keys; a scene file refuses the second."""
    text = MINIMAL.replace("name: tiny\n", "name: tiny\nname: other\n")
    with pytest.raises(InputError, match=r"^bad.yaml:3: key 'name' appears twice$"):
        parse_scene(text, "bad.yaml")


def test_minimal_scene_parses():
    scene = parse_scene(MINIMAL, "tiny.yaml")
    assert scene.n_pedestrians == 10 + 10
    assert scene.free_area == pytest.approx(200 - 8)


def test_a_scene_file_by_path(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(MINIMAL)
    assert load_scene(path).name == "tiny"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda r: r.update(colour="red"), "colour: unknown field"),
        (lambda r: r.pop("bounds"), "bounds: missing field"),
        (lambda r: r["pedestrians"][0].update(speeed=1), "pedestrians[0].speeed: unknown field"),
        (lambda r: r["obstacles"][0]["polygon"].pop(), "obstacles[0]: polygon is not closed"),
        (
            lambda r: r["obstacles"][0].update(polygon=[[8, 4], [12, 6], [12, 4], [8, 6], [8, 4]]),
            "obstacles[0]: polygon intersects itself",
        ),
        (lambda r: r["pedestrians"][0].update(density=0.1), "exactly one of count or density"),
        (
            lambda r: r["pedestrians"][0]["route"]["loop"].__setitem__(1, [10, 5]),
            "pedestrians[0].route.loop[1]: point [10.0, 5.0] is inside obstacle 'box'",
        ),
        (
            lambda r: r["pedestrians"][1]["route"].update(via=[]),
            "pedestrians[1].route: the leg [1.5, 5.0] -> [18.5, 5.0] passes through obstacle",
        ),
        (
            lambda r: r["pedestrians"][0]["route"]["loop"].__setitem__(0, [2, 0.1]),
            "pedestrians[0].route.loop[0]: point [2.0, 0.1] is inside walls[0]",
        ),
        (  # both ends clear of the wall, the leg through it
            lambda r: r["walls"].append([[5, 1], [5, 3]]),
            "pedestrians[0].route: the leg [2.0, 2.0] -> [18.0, 2.0] crosses walls[1]",
        ),
        (  # robot places on a wall, not only in obstacles
            lambda r: r["robot"]["tasks"][0].update(goal=[17, 0.1]),
            "robot.tasks[0].goal: [17.0, 0.1] is within 0.2 m of walls[0]",
        ),
        (lambda r: r["robot"].update(starts=[[3, 0.1, 0]]), "robot.starts[0]: [3.0, 0.1, 0.0] is"),
        (
            lambda r: r["robot"].update(starts=[[3, 5, float("nan")]]),
            "robot.starts[0][2]: Input should be a finite number",
        ),
        (  # not numbers: refused when loaded, not in the simulation
            lambda r: r["pedestrians"][0]["route"].update(width=float("inf")),
            "pedestrians[0].route.width: Input should be a finite number",
        ),
        (  # a flow route's problem, not the loop route's unknown fields
            lambda r: r["pedestrians"][1]["route"]["sources"][0].update(size=[-2, 5]),
            "pedestrians[1].route.sources[0].size[0]: Input should be greater than 0",
        ),
        (lambda r: r["robot"].update(starts=[[10, 5, 0]]), "robot.starts[0]"),
        (
            lambda r: r["robot"]["tasks"][0].update(goal=[11, 5]),
            "robot.tasks[0].goal: [11.0, 5.0] is within 0.2 m of obstacle 'box'",
        ),
        (lambda r: r["robot"]["tasks"][0].update(goal=[30, 5]), "robot.tasks[0].goal"),
        (lambda r: r["pedestrians"][0].update(count=3000), "lower the density"),
        (lambda r: r["pedestrians"][0].update(behavior="boids"), "pedestrians[0].behavior"),
        (  # YAML's true (or yes, on) is not one person, nor a quoted "2" two metres
            lambda r: r["pedestrians"][0].update(count=True),
            "pedestrians[0].count: Input should be a valid integer",
        ),
        (lambda r: r["pedestrians"][0].update(count=2.0), "pedestrians[0].count: Input should be"),
        (
            lambda r: r["pedestrians"][0]["route"].update(width="2"),
            "pedestrians[0].route.width: Input should be a valid number",
        ),
        (lambda r: r["robot"].update(radius=True), "robot.radius: Input should be a valid number"),
        (
            lambda r: r["pedestrians"][1]["route"].update(paired=1),
            "pedestrians[1].route.paired: Input should be a valid boolean",
        ),
        (lambda r: r.update(bounds=[0, 0, -1, 10]), "bounds: expected"),
        (  # a misspelt field: the unknown name first, the missing one beside it
            lambda r: r.update(robots=r.pop("robot")),
            "robots: unknown field (and 1 more: robot: missing field)",
        ),
    ],
)
def test_bad_scenes_name_the_file_and_field(change, expected):
    with pytest.raises(InputError) as info:
        parse_scene(edit(change), "bad.yaml")
    message = str(info.value)
    assert message.startswith("bad.yaml: ")
    assert expected in message
    assert "\n" not in message


def test_yaml_is_loaded_safely():
    # A python object tag must not be constructed (safe loader), only rejected.
    text = "!!python/object/apply:os.system ['echo hacked']\n"
    with pytest.raises(InputError, match="not valid YAML"):
        parse_scene(text, "evil.yaml")


def test_not_a_mapping_and_unknown_scene():
    with pytest.raises(InputError, match="expected a mapping"):
        parse_scene("- 1\n- 2\n", "list.yaml")
    with pytest.raises(InputError, match="no such scene; built-in scenes are canteen"):
        load_scene("atrium")


def test_route_point_outside_bounds():
    text = textwrap.dedent(MINIMAL).replace("[18, 8], [2, 8]", "[18, 8], [2, 12]")
    with pytest.raises(InputError, match=r"loop\[3\]: point \[2.0, 12.0\] is outside the bounds"):
        parse_scene(text, "bad.yaml")


def test_patrol_legs_must_avoid_obstacles():
    def change(r):
        r["robot"]["patrol"] = [[3, 5], [17, 5]]  # straight through the box

    with pytest.raises(InputError, match=r"robot.patrol\[0\]: the leg .* passes through 'box'"):
        parse_scene(edit(change), "bad.yaml")
