"""The whole evaluation as a list of episodes, each a pure function of its inputs.

An `Episode` names what to run (kind, scene, method, seed); `run_episode` runs it from
(`ReproduceConfig`, episode, flow map) alone and returns a JSON record, so any process on
any machine computes the same record. Kinds:

- ``mapping``: per scene, the mapping experiment on the scene's patrol (method "", seed
  ``seed + 1000``), whose robot map the scene's localization episodes use, and, when
  there are navigation runs, ``navigation_maps`` mapping runs along the planners' paths
  through the scene's tasks (method ``"tasks"``, seeds ``seed + 1000`` on,
  `crowdmap.experiments.navigation.navigation_route`); navigation run i takes task
  ``t = i % tasks`` for the ``k = i // tasks``-th time and drives on map
  ``(t + k) % navigation_maps`` (`ReproduceConfig.navigation_map`, `map_for`), so every
  task meets every map;
- ``localization`` (per scene and seed): the four localizers on one patrol (Table 1);
- ``navigation`` (per scene, ``localizer/planner`` and run): one run to a task (Table 2);
- ``replay`` (per recording given with ``data``): held-out map quality and replay
  localization on a real recording.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from dataclasses import asdict, dataclass, field
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from crowdmap import __version__
from crowdmap._config import Count, NonNegativeCount, settings
from crowdmap.errors import InputError
from crowdmap.experiments.localization import METHODS, LocalizationConfig, run_localization
from crowdmap.experiments.mapping import MappingConfig, run_mapping
from crowdmap.experiments.navigation import (
    NAV_LOCALIZERS,
    NavigationConfig,
    navigation_mapping_config,
    run_navigation,
)
from crowdmap.flowmap import FlowMap
from crowdmap.planning.planners import PLANNERS
from crowdmap.sim.scene import builtin_scenes, load_scene

KINDS = ("mapping", "localization", "navigation", "replay")
#: The installed packages whose versions can change a sweep's numbers.
RESULT_PACKAGES = ("numpy", "scipy", "shapely", "navground")
#: The method of the mapping episode whose map the navigation episodes use.
TASK_MAP = "tasks"


@settings
class ReproduceConfig:
    """Everything that determines the results (hashed and stored with them).

    Attributes
    ----------
    scenes
        Built-in scene names.
    seed
        Base seed: mapping uses ``seed + 1000``, localization seeds ``seed .. seed + n - 1``,
        navigation run i crowd seed ``seed + i`` and the navigation map of mapping seed
        ``seed + 1000 + navigation_map(scene, i)``.
    mapping
        The mapping experiment (the mapping table and the patrol map that localization
        uses); its ``route`` must be None (the scene's patrol).
    localization, localization_seeds
        Table 1: the localization experiment and its seeds per scene. Its runs use the
        mapping experiment's map, so its ``mapping_duration`` must be the mapping's.
    navigation, navigation_runs, localizers, planners
        Table 2: the navigation experiment (its own ``mapping_duration`` and
        ``mapping_planners`` set the mapping run along the tasks that builds its map),
        runs per combination, and the combinations (``ground-truth`` is the reference
        row; the paper's are ``amcl`` and ``crowd``).
    navigation_maps
        Navigation maps per scene, each from its own mapping run (mapping seeds
        ``seed + 1000`` on); the runs of each task rotate through them
        (`navigation_map`), so Table 2's cells average over maps as well as crowds and
        no task is driven on one map only (how much one map decides a cell:
        ``benchmarks/map_seed_spread.py``).
    data
        Recordings (ETH/UCY scene folders or obsmat files) for the real-crowd results.
    """

    scenes: tuple[str, ...] = ("fountain", "canteen", "conference")
    seed: NonNegativeCount = 0
    mapping: MappingConfig = field(default_factory=MappingConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    localization_seeds: NonNegativeCount = 10
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    navigation_runs: NonNegativeCount = 50
    navigation_maps: Count = 3
    localizers: tuple[str, ...] = NAV_LOCALIZERS
    planners: tuple[str, ...] = PLANNERS
    data: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        known = builtin_scenes()
        for s in self.scenes:
            if s not in known:
                raise InputError(f"scene: expected one of {', '.join(known)}, got {s!r}")
        if not self.scenes:
            raise InputError("scenes: expected at least one scene")
        for name in self.localizers:
            if name not in NAV_LOCALIZERS:
                raise InputError(
                    f"localizer: expected one of {', '.join(NAV_LOCALIZERS)}, got {name!r}"
                )
        for name in self.planners:
            if name not in PLANNERS:
                raise InputError(f"planner: expected one of {', '.join(PLANNERS)}, got {name!r}")
        for name in ("scenes", "localizers", "planners", "data"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise InputError(f"{name}: expected distinct names, got {list(values)}")
        if self.mapping.route is not None:
            raise InputError(
                "mapping.route: expected None (the sweep maps each scene along its patrol)"
            )
        if self.localization.episode != self.mapping.episode:
            raise InputError(
                "localization.episode: expected mapping.episode's settings: the sweep's "
                "localization runs use the map the mapping experiment built"
            )
        if self.localization.mapping_duration != self.mapping.mapping_duration:
            raise InputError(
                "localization.mapping_duration: expected mapping.mapping_duration "
                f"({self.mapping.mapping_duration:g} s), got "
                f"{self.localization.mapping_duration:g} s: the sweep's localization runs "
                "use the mapping experiment's map"
            )

    def as_dict(self) -> dict[str, Any]:
        """JSON form, with the versions of crowdmap and of the packages that compute
        its results (another version may give other numbers, so a sweep is not resumed
        across an upgrade)."""
        versions = {name: metadata.version(name) for name in RESULT_PACKAGES}
        return {"crowdmap_version": __version__, "versions": versions, **asdict(self)}

    def to_json(self) -> str:
        """Canonical JSON (sorted keys), what `hash` digests."""
        return json.dumps(self.as_dict(), sort_keys=True)

    @property
    def hash(self) -> str:
        """First 16 hex digits of the SHA-256 of `to_json`."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]

    def episodes(self) -> list[Episode]:
        """Every episode of the sweep, in the order they are started: mapping first, then
        the replays and localization, then navigation run by run (run i in every scene
        and combination before run i + 1), so that a sweep stopped early holds the same
        number of runs, give or take one, in every cell of Table 2."""
        out = [Episode("mapping", s, "", self.seed + 1000) for s in self.scenes]
        used = {
            s: sorted({self.navigation_map(s, i) for i in range(self.navigation_runs)})
            for s in self.scenes
        }
        out += [
            Episode("mapping", s, TASK_MAP, map_seed)
            for j, map_seed in enumerate(self.navigation_map_seeds)
            for s in self.scenes
            if j in used[s]
        ]
        for path in self.data:
            out.append(Episode("replay", recording_name(path), path, self.seed))
        for s in self.scenes:
            for k in range(self.localization_seeds):
                out.append(Episode("localization", s, "", self.seed + k))
        for i in range(self.navigation_runs):
            for s in self.scenes:
                for loc in self.localizers:
                    for plan in self.planners:
                        out.append(Episode("navigation", s, f"{loc}/{plan}", self.seed + i, i))
        return out

    def navigation_map(self, scene: str, run: int) -> int:
        """Which of the scene's navigation maps (0 .. navigation_maps - 1) run `run`
        drives on: run i takes task ``t = i % tasks`` for the ``k = i // tasks``-th time
        and map ``(t + k) % navigation_maps`` (k from 0), so every task meets every map
        in turn."""
        tasks = task_count(scene)
        return (run % tasks + run // tasks) % self.navigation_maps

    def navigation_map_seed(self, scene: str, run: int) -> int:
        """The mapping seed of the navigation map that navigation run `run` drives on."""
        return self.navigation_map_seeds[self.navigation_map(scene, run)]

    @property
    def navigation_map_seeds(self) -> tuple[int, ...]:
        """The mapping seeds of the navigation maps, map j's at index j."""
        return tuple(self.seed + 1000 + j for j in range(self.navigation_maps))


@cache
def task_count(scene: str) -> int:
    """How many robot tasks the built-in scene `scene` has (navigation run i takes task
    ``i % task_count(scene)``)."""
    return len(load_scene(scene).robot.tasks)


def recording_name(path: str) -> str:
    """A recording's short name: its folder for ``.../zara01/obsmat.txt``, else its stem."""
    p = Path(path)
    return p.parent.name if p.name == "obsmat.txt" and p.parent.name else p.stem


#: The short sweep of ``crowdmap reproduce --quick`` (a few minutes on 2 cores): the
#: paper's two localizers only, and timeouts of 3 s per metre.
QUICK = ReproduceConfig(
    mapping=MappingConfig(mapping_duration=120.0, testing_windows=1),
    localization=LocalizationConfig(duration=60.0, mapping_duration=120.0),
    localization_seeds=2,
    navigation=NavigationConfig(mapping_duration=120.0, timeout_per_metre=3.0),
    navigation_runs=2,
    navigation_maps=2,
    localizers=("amcl", "crowd"),
)


@dataclass(frozen=True)
class Episode:
    """One unit of work.

    Attributes
    ----------
    kind
        One of `KINDS`.
    scene
        Scene name (for ``replay``, the recording's name).
    method
        ``"<localizer>/<planner>"`` for navigation, the recording path for replay,
        `TASK_MAP` for the navigation map's mapping run, else "".
    seed
        Seed of the episode.
    run
        Navigation run index (selects the task), else 0.
    """

    kind: str
    scene: str
    method: str
    seed: int
    run: int = 0

    @property
    def key(self) -> str:
        """Unique name within a sweep."""
        return f"{self.kind}/{self.scene}/{self.method}/{self.seed}/{self.run}"


def map_bytes(flow_map: FlowMap) -> bytes:
    """A flow map as the bytes of its ``.npz`` file."""
    with tempfile.TemporaryDirectory() as tmp:
        return flow_map.save(Path(tmp) / "map.npz").read_bytes()


def map_from_bytes(data: bytes) -> FlowMap:
    """Inverse of `map_bytes`."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "map.npz"
        path.write_bytes(data)
        return FlowMap.load(path)


def run_episode(
    config: ReproduceConfig, episode: Episode, flow_map: FlowMap | None = None
) -> tuple[dict[str, Any], bytes | None]:
    """Run one episode; returns its JSON record and optional binary data (the flow map of
    a mapping episode). Localization and navigation need the scene's `flow_map`."""
    if episode.kind == "mapping":
        return _mapping(config, episode)
    if episode.kind == "replay":
        return _replay(config, episode), None
    if flow_map is None:
        raise InputError(f"{episode.key}: needs the scene's flow map")
    scene = load_scene(episode.scene)
    if episode.kind == "localization":
        cfg = config.localization
        run = run_localization(scene, episode.seed, cfg, flow_map=flow_map)
        every = max(1, round(1.0 / cfg.episode.engine.dt))
        record: dict[str, Any] = {m: run.errors(m) for m in METHODS}
        record["time"] = run.time[::every].tolist()
        record["error"] = {m: run.position_error(m)[::every].round(4).tolist() for m in METHODS}
        record["people_seen"] = run.people_seen[::every].tolist()
        record["truth"] = run.truth[::every, :2].round(3).tolist()
        record["estimates"] = {m: run.estimates[m][::every, :2].round(3).tolist() for m in METHODS}
        return record, None
    if episode.kind == "navigation":
        loc, plan = episode.method.split("/")
        task = episode.run % task_count(episode.scene)
        trip = run_navigation(scene, flow_map, loc, plan, task, episode.seed, config.navigation)
        return {
            **trip.record(with_paths=True),
            "map_seed": config.navigation_map_seed(episode.scene, episode.run),
        }, None
    raise InputError(f"episode kind: expected one of {', '.join(KINDS)}, got {episode.kind!r}")


def map_for(config: ReproduceConfig, episode: Episode) -> tuple[str, str, int]:
    """The (scene, method, seed) of the mapping episode whose map `episode` needs."""
    if episode.kind == "navigation":
        return (episode.scene, TASK_MAP, config.navigation_map_seed(episode.scene, episode.run))
    return (episode.scene, "", config.seed + 1000)


def _mapping(config: ReproduceConfig, episode: Episode) -> tuple[dict[str, Any], bytes]:
    scene = load_scene(episode.scene)
    cfg = (
        navigation_mapping_config(scene, episode.seed, config.navigation)
        if episode.method == TASK_MAP
        else config.mapping
    )
    result = run_mapping(scene, episode.seed, cfg)
    record = result.summary()
    grid = result.truth_map.grid
    quality = result.testing[-1] if result.testing else result.mapping[-1]
    record["loss"] = {
        "origin": list(grid.origin),
        "resolution": grid.resolution,
        "values": [
            [None if np.isnan(v) else round(float(v), 3) for v in row] for row in quality.loss
        ],
        "unmapped": quality.unmapped.tolist(),
    }
    return record, map_bytes(result.robot_map)


def _replay(config: ReproduceConfig, episode: Episode) -> dict[str, Any]:
    from crowdmap.datasets import read_tracks
    from crowdmap.experiments.replay import replay_localize
    from crowdmap.mapper import CrowdMapper, watch_recording
    from crowdmap.metrics import held_out_score
    from crowdmap.observations import observations_from_tracks

    tracks = read_tracks(episode.method)
    split = float(tracks.t.min()) + 0.6 * tracks.duration
    mapper = CrowdMapper(seed=episode.seed)
    mapper.fit(observations_from_tracks(tracks, until=split))
    watch_recording(mapper, tracks, until=split)
    flow_map = mapper.flow_map()
    held = observations_from_tracks(tracks, start=split)
    score = held_out_score(flow_map, held, min_speed=mapper.min_speed, dt=mapper.dt)
    replay = replay_localize(tracks, flow_map, split, seed=episode.seed)
    return {
        "recording": episode.method,
        "pedestrians": len(np.unique(tracks.id)),
        "duration": tracks.duration,
        "held_out": score.as_dict(),
        "track": replay.track_id,
        "odometry": replay.errors("odometry"),
        "crowd": replay.errors("crowd"),
    }
