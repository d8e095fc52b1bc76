"""The only module that talks to navground: builds its world from a scene and steps it.

navground (C++ core, Python bindings) provides the physics: ORCA / SocialForce / HRVO
collision avoidance, omnidirectional pedestrians, a two-wheel differential-drive robot,
walls, disc obstacles, collision resolution and a 2-D lidar that pedestrians block.
Everything else (routes, sensors other than the lidar, recording) is crowdmap's.

Facts about navground 0.7 this adapter relies on (each was checked by experiment):

- it computes in float32; positions are read back as float32 and widened to float64 here;
- agents see nothing without a state estimation, so each gets a ``BoundedStateEstimation``
  (walls and discs always, neighbours within its range);
- ORCA is deterministic (no randomness); the only noise, the lidar's, is seeded here;
- a teleported agent is invisible to its neighbours for one step unless the spatial index
  is refreshed (``space_agents_apart(0, False, 1)``), which `teleport` does;
- ``Target.Velocity`` keeps the robot's behaviour as its avoidance policy; its angular speed comes
  from the behaviour, the differential drive clips what it cannot do;
- a 2-pi lidar with ``resolution`` n spans its field of view with both ends included, so
  the field of view is set to 2 pi (n - 1) / n for n distinct beams at -pi + 2 pi k / n;
- its range noise is added to every beam, including those that hit nothing, which then
  come back clipped just below the maximum range as if something stood there (in a
  fountain scan, 53 of 70 no-return beams): the lidar is therefore run without noise and
  this adapter adds the noise to the beams that return, as a real lidar reports no
  return as its maximum range.
"""

from __future__ import annotations

import math
import time
from dataclasses import field
from itertools import pairwise

import navground.core as core
import navground.core.behavior_modulations as modulations
import navground.sim as ngsim
import numpy as np
from numpy.typing import NDArray

from crowdmap._config import Count, Flag, NonNegative, Positive, PositiveOrInf, settings
from crowdmap.errors import InputError, SimulationError
from crowdmap.geometry import wrap_angle
from crowdmap.sim.scene import Scene

# Steps a navground recorder keeps before it is replaced (bounds its memory to ~8 MB).
_RECORD_SPAN = 1000

_BEHAVIORS = {
    "orca": core.behaviors.ORCABehavior,
    "social_force": core.behaviors.SocialForceBehavior,
    "hrvo": core.behaviors.HRVOBehavior,
    "hl": core.behaviors.HLBehavior,
    "dummy": core.behaviors.DummyBehavior,
}
#: The robot's reactive behaviours: every navground behaviour ("dummy" avoids nothing).
ROBOT_BEHAVIORS = tuple(_BEHAVIORS)


def _avoidance(
    name: str, sensing_range: float, time_horizon: float, safety_margin: float
) -> core.Behavior:
    """A navground behaviour `name` that considers what lies within `sensing_range` m
    and, for ORCA, collisions predicted within `time_horizon` s.

    navground's ``Behavior.horizon`` is a distance (the part of the surroundings the
    behaviour considers), while ORCA's prediction horizon is its own ``time_horizon``
    property; the other behaviours have none.
    """
    behavior = _BEHAVIORS[name]()
    behavior.horizon = sensing_range
    behavior.safety_margin = safety_margin
    if name == "orca":
        behavior.time_horizon = time_horizon
    return behavior


def _behavior(agent: ngsim.Agent) -> core.Behavior:
    """`agent`'s behaviour (every agent of an `Engine` is made with one)."""
    behavior = agent.behavior
    assert behavior is not None
    return behavior


@settings
class RobotControl:
    """The robot's reactive layer: a navground behaviour on a differential drive.

    The behaviour turns the path follower's velocity request into wheel commands that
    avoid the people and the walls within the robot's sensing range, in the robot's own
    frame, so it never depends on the localizer's estimate.

    Attributes
    ----------
    behavior
        One of `ROBOT_BEHAVIORS`: ``"orca"`` (van den Berg et al. 2011), ``"hrvo"``
        (Snape et al. 2011), ``"hl"`` (human-like, Guzzi et al. 2013), ``"social_force"``
        (Helbing & Molnar 1995) or ``"dummy"`` (no avoidance, a reference). The default,
        ORCA, is what the simulated pedestrians run: ORCA shares the avoidance of each
        pair between both agents, so a robot that does not take its half is run into
        by the people who expect it to (with HL, the contacts were faster pedestrians
        reaching the robot from behind while it moved with the flow). With the drive's
        limits it had the most successes of every behaviour in
        ``benchmarks/controller_comparison.py`` (crowd seeds 100-111, not the reported
        ones; the README gives the table).
    effective_center
        ORCA only: plan for a point ahead of the wheel axis, navground's handling of a
        non-holonomic robot (otherwise ORCA plans holonomic velocities that the drive
        can only approximate by turning on the spot). Off by default: it collided more
        (navground's ORCA header marks its effective-centre handling as unfinished).
    max_angular_speed
        Turn-rate limit, rad/s (nav2's velocity smoother default, 2.5; the wheels alone
        would allow 2 x speed / axis, 6.1 rad/s).
    max_acceleration, max_angular_acceleration
        Acceleration limits, m/s² and rad/s² (nav2's velocity smoother defaults, 2.5 and
        3.2); inf disables them.
    horizon
        ORCA only: the time horizon of its collision prediction, s (the other
        behaviours have none; every behaviour considers what the robot senses). Shorter
        than the pedestrians' 5 s: a long horizon fills the robot's velocity space with
        constraints from people who would pass anyway, and in a dense crowd ORCA then
        asks for late, large corrections that a differential drive executes by
        braking in someone's way. 2.5 s had the most successes of 1.5, 2.5 and 5 s on
        tuning seeds (the README's controller section gives the runs).
    safety_margin
        Extra clearance kept from people and walls, m.
    """

    behavior: str = "orca"
    effective_center: Flag = False
    max_angular_speed: PositiveOrInf = 2.5
    max_acceleration: PositiveOrInf = 2.5
    max_angular_acceleration: PositiveOrInf = 3.2
    horizon: Positive = 2.5
    safety_margin: NonNegative = 0.05

    def __post_init__(self) -> None:
        if self.behavior not in ROBOT_BEHAVIORS:
            raise InputError(
                f"robot behavior: expected one of {', '.join(ROBOT_BEHAVIORS)}, "
                f"got {self.behavior!r}"
            )

    def behavior_for(self, max_speed: float, sensing_range: float) -> core.Behavior:
        """A navground behaviour with these settings, for a robot of `max_speed` m/s that
        senses people up to `sensing_range` m away."""
        rb = _avoidance(self.behavior, sensing_range, self.horizon, self.safety_margin)
        rb.optimal_speed = max_speed
        if self.behavior == "orca":
            rb.set("effective_center", self.effective_center)
        if math.isfinite(self.max_acceleration) or math.isfinite(self.max_angular_acceleration):
            limit = modulations.LimitAccelerationModulation()
            limit.set("max_acceleration", self.max_acceleration)
            limit.set("max_angular_acceleration", self.max_angular_acceleration)
            rb.add_modulation(limit)
        return rb


@settings
class EngineConfig:
    """Physics settings.

    Attributes
    ----------
    dt
        Simulation step, s.
    pedestrian_sensing_range
        How far a pedestrian's avoidance looks for other people, m. 3 m keeps dense crowds
        moving and steps faster than 5 m (``python benchmarks/crowd_health.py --scenes
        fountain --duration 120 --pedestrian-range R``; the README gives the numbers).
    robot_sensing_range
        How far the robot's avoidance looks for people, m (its perception range).
    horizon
        The pedestrians' avoidance time horizon, s: ORCA ignores a collision predicted
        further ahead (navground's own default is 10 s).
    safety_margin
        Extra clearance kept by the pedestrians' avoidance, m (from each other, the walls
        and the robot). At the scenes' densities (Fruin's level of service A: free flow,
        no conflicts) real pedestrians do not touch; with a smaller margin the simulated
        ones touched each other often, and 0.15 m is the largest that kept the crowd's
        speed and jams as they were (margins compared with the robot out of the scene,
        before any navigation run, ``python benchmarks/crowd_health.py``; the README's
        "Crowd health" gives the numbers).
    robot
        The robot's reactive layer.
    wheel_axis
        Distance between the robot's wheels, m (a Turtlebot's is about 0.23 m).
    lidar_beams, lidar_range, lidar_noise
        Lidar beams over 360 degrees, maximum range (m) and range noise std (m).
    """

    dt: Positive = 0.1
    pedestrian_sensing_range: Positive = 3.0
    robot_sensing_range: Positive = 5.0
    horizon: Positive = 5.0
    safety_margin: NonNegative = 0.15
    robot: RobotControl = field(default_factory=RobotControl)
    wheel_axis: Positive = 0.23
    lidar_beams: Count = 360
    lidar_range: Positive = 10.0
    lidar_noise: NonNegative = 0.02


class Engine:
    """A navground world holding a scene's geometry, its pedestrians and one robot.

    Pedestrian i is navground agent i; the robot is the last agent.

    Parameters
    ----------
    scene
        Geometry and robot size.
    positions, radius, speed, group
        Pedestrians: initial positions (N, 2) m, radii (N,) m, preferred speeds (N,) m/s,
        group index (N,) into ``scene.pedestrians`` (selects the behaviour).
    robot_pose
        Initial robot pose (x, y, theta).
    config
        Physics settings.
    seed
        Seed of the lidar noise.
    """

    def __init__(
        self,
        scene: Scene,
        positions: NDArray[np.float64],
        radius: NDArray[np.float64],
        speed: NDArray[np.float64],
        group: NDArray[np.int64],
        robot_pose: NDArray[np.float64],
        config: EngineConfig,
        seed: int,
    ) -> None:
        self.config = config
        world = ngsim.World()
        for wall in scene.walls:
            for a, b in pairwise(wall):
                world.add_wall(ngsim.Wall(a, b))
        for o in scene.obstacles:
            if o.circle is not None:
                world.add_obstacle(ngsim.Obstacle(o.circle.center, o.circle.radius))
            else:
                assert o.polygon is not None
                for a, b in pairwise(o.polygon):
                    world.add_wall(ngsim.Wall(a, b))
        self._peds = []
        for i in range(positions.shape[0]):
            behavior = _avoidance(
                scene.pedestrians[int(group[i])].behavior,
                config.pedestrian_sensing_range,
                config.horizon,
                config.safety_margin,
            )
            behavior.optimal_speed = float(speed[i])
            agent = ngsim.Agent(
                radius=float(radius[i]),
                behavior=behavior,
                kinematics=core.kinematics.OmnidirectionalKinematics(
                    max_speed=float(speed[i]) * 1.3
                ),
                state_estimations=[
                    ngsim.state_estimations.BoundedStateEstimation(
                        range=config.pedestrian_sensing_range
                    )
                ],
            )
            agent.position = positions[i]
            world.add_agent(agent)
            self._peds.append(agent)
        self._ped_index = {id(agent): i for i, agent in enumerate(self._peds)}
        #: Pairs of pedestrians (K, 2), indices into the crowd, touching after the last step.
        self.pedestrian_contacts = np.zeros((0, 2), dtype=np.int64)
        rb = config.robot.behavior_for(scene.robot.max_speed, config.robot_sensing_range)
        self.robot = ngsim.Agent(
            radius=scene.robot.radius,
            behavior=rb,
            kinematics=core.kinematics.TwoWheelsDifferentialDriveKinematics(
                max_speed=scene.robot.max_speed,
                wheel_axis=config.wheel_axis,
                max_angular_speed=config.robot.max_angular_speed,
            ),
            # the dummy behaviour senses nothing (navground warns at every step if given
            # a geometric state estimation it cannot use)
            state_estimations=[]
            if config.robot.behavior == "dummy"
            else [ngsim.state_estimations.BoundedStateEstimation(range=config.robot_sensing_range)],
        )
        # navground's stub gives position its getter's float32 array; it takes any 2-vector
        self.robot.position = robot_pose[:2]  # type: ignore[assignment]
        self.robot.orientation = float(robot_pose[2])
        rb.target = core.Target.Velocity((0.0, 0.0))
        world.add_agent(self.robot)
        world.seed = int(seed)
        self.world = world
        n = config.lidar_beams
        self._lidar = ngsim.state_estimations.LidarStateEstimation(
            range=config.lidar_range,
            start_angle=-math.pi,
            field_of_view=2 * math.pi * (n - 1) / n,
            resolution=n,
            error_std_dev=0.0,  # added by `lidar`, to returns only (module docstring)
        )
        self._lidar_noise = float(config.lidar_noise)
        self._lidar_range = float(config.lidar_range)
        self._lidar_rng = np.random.default_rng(int(seed))
        self._lidar_state = core.SensingState()
        self._lidar.prepare_state(self._lidar_state)
        self.lidar_angles = -math.pi + 2 * math.pi * np.arange(n) / n
        self._targets = np.full((len(self._peds), 2), np.nan)
        self._steps = 0
        #: Wall time spent inside navground's world update so far, s (for profiling).
        self.physics_seconds = 0.0
        self._start_recording()

    def _start_recording(self) -> None:
        """A fresh navground recorder, used only to read all states in one call.

        It keeps every step it has seen (about 8 KB per step with 325 people), so it is
        replaced every `_RECORD_SPAN` steps; starting one does not touch the world.
        """
        self._record = ngsim.ExperimentalRun(
            self.world,
            time_step=self.config.dt,
            steps=10**9,
            record_config=ngsim.RecordConfig(pose=True, twist=True),
        )
        self._record.start()
        self._record.update()
        self._recorded = 0

    @property
    def time(self) -> float:
        """Simulated time, s (counted in steps, free of float32 drift)."""
        return self._steps * self.config.dt

    def set_targets(self, targets: NDArray[np.float64]) -> None:
        """Point each pedestrian (N, 2 world, m) at a target; unchanged ones cost nothing."""
        changed = np.flatnonzero(np.any(targets != self._targets, axis=1))
        for i in changed:
            _behavior(self._peds[i]).target = core.Target.Point(targets[i], tolerance=0.3)
        self._targets[changed] = targets[changed]

    def teleport(self, indices: NDArray[np.int64], positions: NDArray[np.float64]) -> None:
        """Move pedestrians (indices into the crowd) to new positions, at rest."""
        for i, p in zip(indices, positions, strict=True):
            agent = self._peds[int(i)]
            agent.position = p
            agent.twist = core.Twist2((0.0, 0.0), 0.0)
        if len(indices):
            self.world.space_agents_apart(0.0, False, 1)

    def command_robot(self, velocity_world: NDArray[np.float64]) -> None:
        """The robot's desired velocity for the next step, world frame, m/s; ORCA avoids."""
        _behavior(self.robot).target = core.Target.Velocity(
            (float(velocity_world[0]), float(velocity_world[1]))
        )

    def park_robot(self) -> None:
        """Take the robot out of the scene (far away, disabled), so the crowd walks as if
        it had never been there."""
        self.robot.position = (1e5, 1e5)  # type: ignore[assignment]  # navground stub, see __init__
        self.robot.twist = core.Twist2((0.0, 0.0), 0.0)
        _behavior(self.robot).target = core.Target.Velocity((0.0, 0.0))
        self.robot.enabled = False
        self.world.space_agents_apart(0.0, False, 1)

    def step(self) -> list[str]:
        """Advance one step. Returns what the robot collided with (``"pedestrian"``,
        ``"wall"``, ``"obstacle"``), one entry per contact during the step; the contacts
        between pedestrians are left in `pedestrian_contacts`.

        Raises
        ------
        SimulationError
            If the robot's pose is no longer finite (its behaviour returned NaN).
        """
        start = time.perf_counter()
        self.world.update(self.config.dt)
        self.physics_seconds += time.perf_counter() - start
        if not (np.all(np.isfinite(self.robot.position)) and math.isfinite(self.robot.orientation)):
            # navground's Python social force can take the square root of a negative
            # rounding residue and return a NaN velocity; nothing after that is physics
            raise SimulationError(
                f"t = {self.time + self.config.dt:.1f} s: the robot's "
                f"{self.config.robot.behavior!r} behaviour moved it to a non-finite pose"
            )
        self._steps += 1
        self._recorded += 1
        if self._recorded >= _RECORD_SPAN:
            self._start_recording()
        else:
            self._record.update()
        hits, pairs = [], []
        for a, b in self.world.collisions:
            if isinstance(a, ngsim.Agent) and isinstance(b, ngsim.Agent):
                i, j = self._ped_index.get(id(a)), self._ped_index.get(id(b))
                if i is not None and j is not None:
                    pairs.append((min(i, j), max(i, j)))
                    continue
            if a is self.robot or b is self.robot:
                other = b if a is self.robot else a
                hits.append(
                    "pedestrian"
                    if isinstance(other, ngsim.Agent)
                    else "wall"
                    if isinstance(other, ngsim.Wall)
                    else "obstacle"
                )
        self.pedestrian_contacts = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        return hits

    def states(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Pedestrian positions (N, 2) m, velocities (N, 2) m/s and the robot's pose (3,)."""
        poses = np.asarray(self._record.poses[-1], dtype=np.float64)
        twists = np.asarray(self._record.twists[-1], dtype=np.float64)
        n = len(self._peds)
        robot = poses[n].copy()
        robot[2] = wrap_angle(robot[2])  # navground does not wrap headings
        return poses[:n, :2].copy(), twists[:n, :2].copy(), robot

    def lidar(self) -> NDArray[np.float64]:
        """One scan from the robot's current pose: ranges (B,) m, beams at `lidar_angles`
        (robot frame, counter-clockwise from behind); `lidar_range` where nothing is hit."""
        self._lidar.update(self.robot, self.world, self._lidar_state)
        ranges = np.asarray(self._lidar.read_ranges(self._lidar_state), dtype=np.float64)
        noise = self._lidar_rng.normal(0.0, self._lidar_noise, ranges.shape)
        hit = ranges < self._lidar_range
        # a return stays a return: clipped below the maximum range, never above it
        noisy = np.clip(ranges + noise, 0.0, np.nextafter(self._lidar_range, 0.0))
        return np.where(hit, noisy, self._lidar_range)
