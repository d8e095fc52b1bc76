"""Scenes: the static world, its crowd and the robot's tasks, read from YAML.

A scene file is a mapping with these keys (metres, seconds, radians, world frame; unknown
keys are errors):

``name`` (str), ``description`` (str, optional)
``bounds``
    [x_min, y_min, x_max, y_max]. The area ``(x_max - x_min) * (y_max - y_min)`` is what
    densities refer to (pedestrians per square metre of the scene, as in the paper).
``walls``
    Optional list of polylines, each a list of >= 2 points [x, y]. Walls are thin (lines).
``obstacles``
    Optional list of solid shapes, each ``{name, polygon: [[x, y], ...]}`` (closed: the last
    point repeats the first; simple, no self-intersection) or ``{name, circle: {center:
    [x, y], radius: r}}``. They block people, the robot and the lidar.
``pedestrians``
    List of groups. Each has ``name``; exactly one of ``count`` (int) or ``density``
    (pedestrians per m² of the bounds); ``radius`` (default 0.25); ``speed`` ``{mean, std,
    min, max}`` (m/s, default 1.3 / 0.2 / 0.5 / 1.8, drawn once per person); ``behavior``
    (``orca`` default, ``social_force``, ``hrvo``); and ``route``, one of

    - ``{loop: [[x, y], ...], width: w, keep_right: d}``: walk the closed waypoint loop
      forever. Each person keeps a lateral offset, uniform in [-w/2, w/2] (default 1 m),
      plus ``keep_right`` metres to the right of the direction of travel (default 0), so
      opposite loops sharing a corridor pass on their right.
    - ``{sources: [region, ...], sinks: [region, ...], via: [[x, y], ...], width, keep_right}``:
      appear in a random source region, walk through the ``via`` points (optional) to a
      random sink region (with ``paired: true``, the sink of the same index as the source),
      then reappear at a source: the group's size, and so the density, stays constant. A
      region is ``{center: [x, y], size: [w, h]}``.
``robot``
    ``radius`` (0.2), ``max_speed`` (0.7), ``starts`` (list of poses [x, y, theta]),
    ``tasks`` (list of ``{start: [x, y, theta], goal: [x, y]}``), ``patrol`` (optional
    waypoint list for mapping runs).

`load_scene` validates all of it and checks the geometry: closed, simple polygons; every
point inside the bounds; no route leg, start, goal, source or sink inside an obstacle (with
the walker's radius); no route leg through a wall; and a crowd that fits in the free area.
Errors name the file and the field, for example
``fountain.yaml: pedestrians[1].route.loop[3]: point [25, 25] is inside obstacle 'fountain'``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cached_property
from importlib import resources
from itertools import pairwise
from os import PathLike
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
    ValidationError,
    model_validator,
)
from shapely import LineString, Point, Polygon, box
from shapely.ops import unary_union

from crowdmap.errors import InputError

#: Largest share of the free area the crowd's discs may cover (beyond it nobody can walk).
MAX_OCCUPANCY = 0.25

# Numbers are strict: YAML's true/false (and yes/no, on/off) or a quoted "2" where a
# number belongs is a mistake in the file, not 1, 0 or 2 (pydantic's lax mode converts them)
Number = Annotated[float, Strict()]
Integer = Annotated[int, Strict()]
XY = tuple[Number, Number]
Pose = tuple[Number, Number, Number]
Positive = Annotated[float, Strict(), Field(gt=0)]
NonNegative = Annotated[float, Strict(), Field(ge=0)]


class _Model(BaseModel):
    # NaN and infinities are refused in every number: a scene is a physical place
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Circle(_Model):
    center: XY
    radius: Positive


class ObstacleSpec(_Model):
    """A solid obstacle: a closed simple polygon or a circle."""

    name: str
    polygon: list[XY] | None = None
    circle: Circle | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> ObstacleSpec:
        if (self.polygon is None) == (self.circle is None):
            raise ValueError("give exactly one of polygon or circle")
        if self.polygon is not None:
            if len(self.polygon) < 4:
                raise ValueError("a polygon needs at least 3 corners and must be closed")
            if self.polygon[0] != self.polygon[-1]:
                raise ValueError("polygon is not closed: the last point must repeat the first")
            if not Polygon(self.polygon).is_valid:
                raise ValueError("polygon intersects itself")
        return self

    @cached_property
    def shape(self) -> Polygon:
        """The obstacle as a shapely polygon (circles as 64-gons)."""
        if self.polygon is not None:
            return Polygon(self.polygon)
        assert self.circle is not None
        return Point(self.circle.center).buffer(self.circle.radius, quad_segs=16)


class Region(_Model):
    center: XY
    size: tuple[Positive, Positive]

    @cached_property
    def shape(self) -> Polygon:
        (cx, cy), (w, h) = self.center, self.size
        return box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


def _route_kind(value: Any) -> str:
    """The tag of a pedestrian group's route: ``"loop"`` if it has a loop, else ``"flow"``."""
    if isinstance(value, dict):
        return "loop" if "loop" in value else "flow"
    return "loop" if isinstance(value, LoopRoute) else "flow"


class LoopRoute(_Model):
    loop: list[XY] = Field(min_length=2)
    width: NonNegative = 1.0
    keep_right: Number = 0.0


class FlowRoute(_Model):
    sources: list[Region] = Field(min_length=1)
    sinks: list[Region] = Field(min_length=1)
    via: list[XY] = []
    paired: Annotated[bool, Strict()] = False
    width: NonNegative = 1.0
    keep_right: Number = 0.0

    @model_validator(mode="after")
    def _pairs(self) -> FlowRoute:
        if self.paired and len(self.sources) != len(self.sinks):
            raise ValueError("paired routes need as many sinks as sources")
        return self

    def journeys(self) -> list[tuple[Region, Region]]:
        """The (source, sink) pairs a walker may take."""
        if self.paired:
            return list(zip(self.sources, self.sinks, strict=True))
        return [(a, b) for a in self.sources for b in self.sinks]


class Speed(_Model):
    mean: Positive = 1.3
    std: NonNegative = 0.2
    min: Positive = 0.5
    max: Positive = 1.8

    @model_validator(mode="after")
    def _ordered(self) -> Speed:
        if not self.min <= self.mean <= self.max:
            raise ValueError("expected min <= mean <= max")
        return self


class PedestrianGroup(_Model):
    name: str
    count: Annotated[Integer, Field(ge=1)] | None = None
    density: Positive | None = None
    radius: Positive = 0.25
    speed: Speed = Speed()
    behavior: Literal["orca", "social_force", "hrvo"] = "orca"
    # a route with a loop is a LoopRoute, any other a FlowRoute: pydantic then reports the
    # problems of that kind alone, not the other kind's unknown fields
    route: Annotated[
        Annotated[LoopRoute, Tag("loop")] | Annotated[FlowRoute, Tag("flow")],
        Discriminator(_route_kind),
    ]

    @model_validator(mode="after")
    def _count_or_density(self) -> PedestrianGroup:
        if (self.count is None) == (self.density is None):
            raise ValueError("give exactly one of count or density")
        return self


class Task(_Model):
    start: Pose
    goal: XY


class RobotSpec(_Model):
    radius: Positive = 0.2
    max_speed: Positive = 0.7
    starts: list[Pose] = Field(min_length=1)
    tasks: list[Task] = []
    patrol: list[XY] = []


class Scene(_Model):
    """A validated scene (see the module docstring for the file format)."""

    name: str
    description: str = ""
    bounds: tuple[Number, Number, Number, Number]
    walls: list[Annotated[list[XY], Field(min_length=2)]] = []
    obstacles: list[ObstacleSpec] = []
    pedestrians: list[PedestrianGroup] = Field(min_length=1)
    robot: RobotSpec

    @model_validator(mode="after")
    def _bounds(self) -> Scene:
        x0, y0, x1, y1 = self.bounds
        if not (x1 > x0 and y1 > y0):
            raise ValueError("bounds: expected [x_min, y_min, x_max, y_max] with max > min")
        return self

    @property
    def area(self) -> float:
        """Area of the bounds, m²."""
        x0, y0, x1, y1 = self.bounds
        return (x1 - x0) * (y1 - y0)

    def group_size(self, group: PedestrianGroup) -> int:
        """Number of people in `group` (its count, or its density times the scene area)."""
        if group.count is not None:
            return group.count
        assert group.density is not None
        return max(1, round(group.density * self.area))

    @property
    def n_pedestrians(self) -> int:
        """Everybody in the scene."""
        return sum(self.group_size(g) for g in self.pedestrians)

    def with_density(self, density: float) -> Scene:
        """The same scene with every pedestrian group scaled so that the whole crowd has
        `density` people per m² of the bounds (the groups keep their shares; the robot,
        geometry and routes are unchanged).

        Raises
        ------
        InputError
            If `density` is not a positive number.
        """
        if not (isinstance(density, int | float) and math.isfinite(density) and density > 0):
            raise InputError(f"density: expected people per m² > 0, got {density!r}")
        scale = density / self.density
        groups = [
            g.model_copy(update={"count": None, "density": self.group_size(g) * scale / self.area})
            for g in self.pedestrians
        ]
        return self.model_copy(update={"pedestrians": groups})

    @property
    def density(self) -> float:
        """Pedestrians per m² of the bounds."""
        return self.n_pedestrians / self.area

    @cached_property
    def solid(self) -> Polygon:
        """Union of all obstacles (empty polygon if none)."""
        return unary_union([o.shape for o in self.obstacles]) if self.obstacles else Polygon()

    @cached_property
    def free_area(self) -> float:
        """Bounds minus obstacles, m²."""
        return box(*self.bounds).difference(self.solid).area

    @cached_property
    def segments(self) -> NDArray[np.float64]:
        """Every wall piece and obstacle edge as segments, shape (S, 2, 2), metres.

        Circles are approximated by 16-gons (for line-of-sight tests, not for physics).
        """
        out: list[tuple[XY, XY]] = []
        for wall in self.walls:
            out += list(pairwise(wall))
        for o in self.obstacles:
            if o.polygon is not None:
                ring = o.polygon
            else:
                assert o.circle is not None  # ObstacleSpec holds exactly one of the two
                disc = Point(o.circle.center).buffer(o.circle.radius, quad_segs=4)
                ring = list(disc.exterior.coords)
            out += list(pairwise([(x, y) for x, y in ring]))
        return np.asarray(out, dtype=np.float64).reshape(-1, 2, 2)


def builtin_scenes() -> list[str]:
    """Names of the scenes shipped with crowdmap."""
    folder = resources.files("crowdmap.sim") / "scenes"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_scene(name_or_path: str | PathLike[str]) -> Scene:
    """Load a built-in scene by name, or a scene file by path, and validate it.

    Raises
    ------
    InputError
        ``file: field: message`` for an unknown scene, unreadable YAML, a schema violation
        or a geometric problem.
    """
    text_name = str(name_or_path)
    if text_name in builtin_scenes():
        ref = resources.files("crowdmap.sim") / "scenes" / f"{text_name}.yaml"
        return parse_scene(ref.read_text(encoding="utf-8"), f"{text_name}.yaml")
    path = Path(name_or_path)
    if not path.is_file():
        raise InputError(
            f"{text_name}: no such scene; built-in scenes are {', '.join(builtin_scenes())}, "
            "or give a scene file path"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError) as exc:
        raise InputError(f"{path}: cannot read a YAML scene file ({exc})") from None
    return parse_scene(text, str(path))


class _DuplicateKey(yaml.YAMLError):
    """A mapping of a scene file repeats `key`, on 1-based `line`."""

    def __init__(self, key: object, line: int) -> None:
        super().__init__(f"key {key!r} appears twice")
        self.key, self.line = key, line


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a mapping that repeats a key (it keeps the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise _DuplicateKey(key, key_node.start_mark.line + 1)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def parse_scene(text: str, source: str) -> Scene:
    """Parse and validate scene YAML `text`; `source` names it in error messages."""
    try:
        raw = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader: no arbitrary objects
    except _DuplicateKey as exc:
        raise InputError(f"{source}:{exc.line}: key {exc.key!r} appears twice") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{source}: not valid YAML ({exc})".replace("\n", " ")) from None
    if not isinstance(raw, dict):
        raise InputError(f"{source}: expected a mapping of scene fields at the top level")
    try:
        scene = Scene.model_validate(raw)
    except ValidationError as exc:
        # a misspelt field is both unknown and, under its right name, missing: name the
        # unknown one first, and the next problem beside it
        errors = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
        first = _problem(errors[0])
        if len(errors) == 1:
            raise InputError(f"{source}: {first}") from None
        others = "1 more" if len(errors) == 2 else f"{len(errors) - 1} more, the first"
        raise InputError(f"{source}: {first} (and {others}: {_problem(errors[1])})") from None
    problem = check_geometry(scene)
    if problem:
        raise InputError(f"{source}: {problem}")
    return scene


def _problem(err: Any) -> str:
    """``where: what`` of one pydantic validation error."""
    where = _loc(err["loc"]) or "scene"
    message = str(err["msg"]).removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        message = "unknown field"
    elif err["type"] == "missing":
        message = "missing field"
    return f"{where}: {message}"


def _loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif i and loc[i - 1] == "route" and part in ("loop", "flow"):
            continue  # the route's tag (`_route_kind`), not a field
        else:
            out += f".{part}" if out else str(part)
    return out


def check_geometry(scene: Scene) -> str | None:
    """The first geometric problem of `scene` as ``field: message``, or None."""
    outer = box(*scene.bounds)

    def outside(p: XY) -> bool:
        return not outer.covers(Point(p))

    def blocked(p: XY, clearance: float) -> str | None:
        """What `p` is within `clearance` of: "obstacle 'name'" or "walls[k]"."""
        for o in scene.obstacles:
            if o.shape.distance(Point(p)) < clearance:
                return f"obstacle {o.name!r}"
        for k, wall in enumerate(scene.walls):
            if LineString(wall).distance(Point(p)) < clearance:
                return f"walls[{k}]"
        return None

    def misplaced(where: str, p: Sequence[float], clearance: float) -> str | None:
        """`where`'s problem if `p` is off the bounds or too close to an obstacle or wall."""
        xy = (p[0], p[1])
        if outside(xy):
            return f"{where}: {list(p)} is outside the bounds"
        hit = blocked(xy, clearance)
        if hit:
            return f"{where}: {list(p)} is within {clearance} m of {hit}"
        return None

    for i, wall in enumerate(scene.walls):
        for j, p in enumerate(wall):
            if outside(p):
                return f"walls[{i}][{j}]: point {list(p)} is outside the bounds"
    for i, o in enumerate(scene.obstacles):
        if not outer.covers(o.shape):
            return f"obstacles[{i}] ({o.name}): not inside the bounds"
    for gi, g in enumerate(scene.pedestrians):
        field = f"pedestrians[{gi}].route"
        r = g.radius
        route = g.route
        if isinstance(route, LoopRoute):
            points = [(f"{field}.loop[{j}]", p) for j, p in enumerate(route.loop)]
            legs = list(zip(route.loop, [*route.loop[1:], route.loop[0]], strict=True))
        else:
            for kind, regions in (("sources", route.sources), ("sinks", route.sinks)):
                for j, reg in enumerate(regions):
                    if not outer.covers(reg.shape):
                        return f"{field}.{kind}[{j}]: region is not inside the bounds"
                    hit = next(
                        (o.name for o in scene.obstacles if o.shape.intersects(reg.shape)), None
                    )
                    if hit:
                        return f"{field}.{kind}[{j}]: region overlaps obstacle {hit!r}"
            points = [(f"{field}.via[{j}]", p) for j, p in enumerate(route.via)]
            legs = sorted(
                {
                    leg
                    for src, snk in route.journeys()
                    for leg in pairwise([src.center, *route.via, snk.center])
                }
            )
        for where, p in points:
            if outside(p):
                return f"{where}: point {list(p)} is outside the bounds"
            hit = blocked(p, r)
            if hit:
                return f"{where}: point {list(p)} is inside {hit} (with radius {r} m)"
        for a, b in legs:
            leg = LineString([a, b])
            for k, wall in enumerate(scene.walls):
                if leg.distance(LineString(wall)) < r:
                    return f"{field}: the leg {list(a)} -> {list(b)} crosses walls[{k}]"
            for o in scene.obstacles:
                if leg.distance(o.shape) < r:
                    return (
                        f"{field}: the leg {list(a)} -> {list(b)} passes through obstacle "
                        f"{o.name!r}"
                    )
    rb = scene.robot
    places: list[tuple[str, Sequence[float]]]
    places = [(f"robot.starts[{j}]", pose) for j, pose in enumerate(rb.starts)]
    for j, task in enumerate(rb.tasks):
        places += [(f"robot.tasks[{j}].start", task.start), (f"robot.tasks[{j}].goal", task.goal)]
    places += [(f"robot.patrol[{j}]", p) for j, p in enumerate(rb.patrol)]
    for where, place in places:
        problem = misplaced(where, place, rb.radius)
        if problem:
            return problem
    closed_patrol = list(rb.patrol) + list(rb.patrol[:1])
    for j, (a, b) in enumerate(pairwise(closed_patrol)):
        leg, where = LineString([a, b]), f"robot.patrol[{j}]: the leg {list(a)} -> {list(b)}"
        for o in scene.obstacles:
            if leg.distance(o.shape) < rb.radius:
                return f"{where} passes through {o.name!r}"
        for k, wall in enumerate(scene.walls):
            if leg.distance(LineString(wall)) < rb.radius:
                return f"{where} crosses walls[{k}]"
    taken = sum(scene.group_size(g) * math.pi * g.radius**2 for g in scene.pedestrians)
    if taken > MAX_OCCUPANCY * scene.free_area:
        return (
            f"pedestrians: {scene.n_pedestrians} people cover {taken:.0f} m², more than "
            f"{MAX_OCCUPANCY:.0%} of the {scene.free_area:.0f} m² free area; lower the density"
        )
    return None
