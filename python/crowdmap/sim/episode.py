"""A simulated episode: a scene's crowd, a robot, its sensors, and the bird's-eye truth.

The interface is gymnasium-style: `CrowdEpisode.reset(seed=...)` starts an episode and
`CrowdEpisode.step(velocity)` advances it by one step of ``config.dt`` seconds. Both return
``(observation, truth)``: what the robot senses, and what really happened (for recording and
evaluation only; a robot must not read it).

Same scene, configuration and seed give the same episode, bit for bit, in any process: the
crowd model (ORCA) has no randomness, and every random draw (speeds, offsets, placements,
journeys, sensor noise) comes from generators seeded from `seed`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._config import Flag, NonNegative, Positive, Share, settings
from crowdmap._validation import as_array
from crowdmap.errors import InputError
from crowdmap.geometry import robot_to_world
from crowdmap.sim.crowd import Crowd
from crowdmap.sim.navground_adapter import Engine, EngineConfig
from crowdmap.sim.scene import Scene
from crowdmap.sim.sensors import OdometryNoise, PedestrianTracker, WheelOdometry


@settings
class SensorConfig:
    """The robot's sensors (see `crowdmap.sim.sensors`).

    Attributes
    ----------
    perception_range
        Pedestrian tracker range, m (360 degrees).
    occlude_static, occlude_people
        Whether walls/obstacles and other people hide pedestrians from the tracker.
    position_noise
        Tracker position noise std per axis, m.
    detection_probability
        Chance that a visible pedestrian is detected in a scan.
    odometry
        Wheel odometry errors (`crowdmap.sim.sensors.OdometryNoise`: per-episode wheel
        scale and wheel-base errors, random wheel errors with variance proportional to the
        distance rolled). The odometry's wheel base is the robot's,
        ``EngineConfig.wheel_axis``.
    """

    perception_range: Positive = 5.0
    occlude_static: Flag = True
    occlude_people: Flag = True
    position_noise: NonNegative = 0.05
    detection_probability: Share = 0.95
    odometry: OdometryNoise = field(default_factory=OdometryNoise)


@settings
class EpisodeConfig:
    """Everything about an episode except the scene and the seed."""

    engine: EngineConfig = field(default_factory=EngineConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)

    def as_dict(self) -> dict[str, object]:
        """Plain JSON-serialisable form (stored with every run)."""
        return asdict(self)


@dataclass(frozen=True)
class Observation:
    """What the robot senses after a step.

    Attributes
    ----------
    time : float
        Seconds since reset.
    track_ids : (M,) int64
        Ids of the pedestrians the tracker sees (stable while a person is in the scene).
    track_xy : (M, 2)
        Their positions in the robot frame (x forward, y left), m.
    lidar : (B,)
        Ranges, m, beams at `CrowdEpisode.lidar_angles` (robot frame); empty (0,) when
        the episode runs without lidar.
    odometry : (3,)
        The wheel odometry's pose estimate (x, y, theta) in its own frame, which starts
        at the robot's start pose.
    """

    time: float
    track_ids: NDArray[np.int64]
    track_xy: NDArray[np.float64]
    lidar: NDArray[np.float64]
    odometry: NDArray[np.float64]


@dataclass(frozen=True)
class Truth:
    """What really happened (bird's-eye ground truth).

    Attributes
    ----------
    time : float
        Seconds since reset.
    robot_pose : (3,)
        True robot pose, world frame.
    ids : (N,) int64
        Every pedestrian's id; a person who leaves at a sink and reappears at a source
        gets a new id (a new person entered).
    xy, velocity : (N, 2)
        Their world positions (m) and velocities (m/s).
    collisions : list of str
        What the robot touched during the step: ``"pedestrian"``, ``"wall"``, ``"obstacle"``.
    """

    time: float
    robot_pose: NDArray[np.float64]
    ids: NDArray[np.int64]
    xy: NDArray[np.float64]
    velocity: NDArray[np.float64]
    collisions: list[str]


class CrowdEpisode:
    """A robot in a simulated crowd.

    Parameters
    ----------
    scene
        The scene (see `crowdmap.sim.scene.load_scene`).
    config
        Physics and sensor settings.
    lidar
        Whether to simulate the lidar scan. Without it ``Observation.lidar`` is empty,
        which saves about a fifth of a millisecond per step when nothing reads the scan;
        nothing else changes (the scan's noise has its own random stream).
    """

    def __init__(
        self, scene: Scene, config: EpisodeConfig | None = None, lidar: bool = True
    ) -> None:
        self.scene = scene
        self.config = config or EpisodeConfig()
        self.lidar = bool(lidar)
        n = self.config.engine.lidar_beams
        self.lidar_angles = -np.pi + 2 * np.pi * np.arange(n) / n
        self._engine: Engine | None = None

    @property
    def dt(self) -> float:
        """Step length, s."""
        return self.config.engine.dt

    def reset(self, seed: int, start: int | ArrayLike = 0) -> tuple[Observation, Truth]:
        """Start a new episode.

        Parameters
        ----------
        seed
            Seed of every random choice in the episode.
        start
            Index into the scene's robot ``starts``, or a pose (x, y, theta).
        """
        if isinstance(start, int | np.integer):
            starts = self.scene.robot.starts
            if not 0 <= int(start) < len(starts):
                raise InputError(f"start: expected an index below {len(starts)}, got {start}")
            pose = np.asarray(starts[int(start)], dtype=np.float64)
        else:
            pose = as_array(start, "start")
            if pose.shape != (3,):
                raise InputError(f"start: expected (x, y, theta), got shape {pose.shape}")
        crowd_rng, tracker_rng, odo_rng, engine_seed = _streams(seed)
        self._crowd = Crowd(self.scene, crowd_rng)
        positions = self._crowd.initial_positions(keep_clear=pose[:2])
        w = self._crowd.walkers
        self._engine = Engine(
            self.scene,
            positions,
            w.radius,
            w.speed,
            w.group,
            pose,
            self.config.engine,
            engine_seed,
        )
        self._engine.set_targets(self._crowd.current_targets())
        s = self.config.sensors
        self._tracker = PedestrianTracker(
            perception_range=s.perception_range,
            occlude_static=s.occlude_static,
            occlude_people=s.occlude_people,
            position_noise=s.position_noise,
            detection_probability=s.detection_probability,
            rng=tracker_rng,
        )
        self._odometry = WheelOdometry(
            s.odometry, wheel_base=self.config.engine.wheel_axis, rng=odo_rng
        )
        self._odometry.reset(pose)
        self._ids = np.arange(len(self._crowd), dtype=np.int64)
        self._next_id = len(self._crowd)
        self._last_pose = pose
        return self._sense([])

    def step(self, velocity: ArrayLike) -> tuple[Observation, Truth]:
        """Advance one step with the robot asking for `velocity`.

        Parameters
        ----------
        velocity
            Desired velocity (vx, vy) in the robot frame (x forward, y left), m/s. The
            robot's ORCA behaviour avoids people on the way and its differential drive does
            what it can (a sideways request turns the robot first).

        Raises
        ------
        SimulationError
            If the robot's behaviour drove it to a non-finite pose (the episode cannot
            go on).
        """
        if self._engine is None:
            raise InputError("step: call reset(seed=...) first")
        v = as_array(velocity, "velocity")
        if v.shape != (2,):
            raise InputError(f"velocity: expected (vx, vy), got shape {v.shape}")
        engine = self._engine
        # the last reading: the engine's recorded states change only when it steps
        positions, velocities, pose = self._states
        targets, respawned, spots = self._crowd.targets(
            positions, velocities, self.dt, keep_clear=pose[:2]
        )
        engine.teleport(respawned, spots)
        engine.set_targets(targets)
        if respawned.size:
            self._ids[respawned] = self._next_id + np.arange(respawned.size)
            self._next_id += respawned.size
        world_v = robot_to_world(v[None, :], (0.0, 0.0, pose[2]))[0]
        engine.command_robot(world_v)
        return self._sense(engine.step())

    @property
    def engine(self) -> Engine:
        """The physics engine (for benchmarks and diagnostics; stepping it directly
        bypasses the sensors)."""
        if self._engine is None:
            raise InputError("engine: call reset(seed=...) first")
        return self._engine

    @property
    def crowd(self) -> Crowd:
        """The crowd's route state (read it for statistics such as ``n_replaced``)."""
        if self._engine is None:
            raise InputError("crowd: call reset(seed=...) first")
        return self._crowd

    def park_robot(self) -> None:
        """Remove the robot from the scene for the rest of the episode (for measuring the
        crowd undisturbed). Later steps ignore their velocity; readings are meaningless."""
        if self._engine is None:
            raise InputError("park_robot: call reset(seed=...) first")
        self._engine.park_robot()

    def _sense(self, collisions: list[str]) -> tuple[Observation, Truth]:
        assert self._engine is not None
        self._states = self._engine.states()
        positions, velocities, pose = self._states
        odometry = self._odometry.update(self._last_pose, pose)
        self._last_pose = pose
        ids, xy = self._tracker.observe(
            pose, self._ids, positions, self._crowd.walkers.radius, self.scene.segments
        )
        t = self._engine.time
        scan = self._engine.lidar() if self.lidar else np.zeros(0)
        observation = Observation(t, ids, xy, scan, odometry)
        truth = Truth(t, pose, self._ids.copy(), positions, velocities, collisions)
        return observation, truth


def _streams(
    seed: int,
) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator, int]:
    """Independent generators for the crowd, tracker and odometry, and the engine's seed."""
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise InputError(f"seed: expected an integer >= 0, got {seed!r}")
    children = np.random.SeedSequence(int(seed)).spawn(4)
    gens = [np.random.default_rng(c) for c in children[:3]]
    engine_seed = int(children[3].generate_state(1, dtype=np.uint32)[0])
    return gens[0], gens[1], gens[2], engine_seed
