"""One way to run a localizer: a small protocol on plain arrays, and a factory by name.

A `Localizer` is stepped once per sensor cycle with what a robot has at hand, none of it a
simulator object:

- the odometry increment since the last step, (dx, dy, dtheta) in the robot frame of the
  last step (what a wheel encoder integrates over one cycle);
- the lidar scan, (B,) ranges, m (or None);
- the crowd movements completed since the last step, (K, 4) ``[x, y, l, theta]`` in the
  robot frame now (`crowdmap.observations.LocalObservations` makes them from tracks);
- the tracked people, (M, 2) positions in the robot frame now, m (the lidar model leaves
  out the beams that end on them).

It returns an `Estimate`: pose, covariance and effective sample size. `make_localizer`
builds any of `METHODS` from one `FilterConfig`:

- ``odometry``: dead reckoning from the start pose (no covariance: NaN);
- ``amcl``: the particle filter with the lidar likelihood field (the AMCL baseline);
- ``crowd``: CrowdLocalizer, the particle filter with the flow measurement model;
- ``fused``: the particle filter with both, each log-likelihood tempered by `Fusion`.

Crowd movements arrive a few per second, not at the filter's update instants, so the
particle localizers keep every movement completed since their last measurement update
(in the odometry frame, so the robot's motion since is accounted for) and use them all at
the next one.
"""

from __future__ import annotations

from typing import Protocol, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._config import Count, Flag, NonNegative, Share, settings
from crowdmap._validation import as_array
from crowdmap.errors import InputError
from crowdmap.geometry import robot_to_world, world_to_robot, wrap_angle
from crowdmap.localization.flow_model import FlowMatchingModel
from crowdmap.localization.lidar_model import LikelihoodFieldModel
from crowdmap.localization.particle_filter import Estimate, ParticleFilter, PoseSampler
from crowdmap.observations import robot_to_world_observations, world_to_robot_observations

#: The localization methods `make_localizer` builds.
METHODS = ("odometry", "amcl", "crowd", "fused")


@settings
class FilterConfig:
    """The particle filter settings every particle localizer shares.

    Attributes
    ----------
    n_particles
        Particle count (the paper's 500).
    alpha
        Motion noise alpha1..alpha4 with nav2 AMCL's meaning, applied once per motion
        update (see `ParticleFilter`). 0.002 each: a standard deviation of 4.5 % of each
        increment, about nine times the simulated odometry's systematic error (0.5 %,
        `crowdmap.sim.sensors.OdometryNoise`); nav2's 0.2 (45 %) is meant for unknown
        robots. Chosen among 0.2, 0.05, 0.01, 0.002 and 0.0005 on the tuning seeds
        100-102 of the three scenes and seeds 10-11 of the replays, never on the seeds
        the README reports.
    update_min_d, update_min_a
        Motion (m, rad) between measurement updates (nav2's defaults 0.25 m, 0.2 rad).
    init_std
        Spread (x m, y m, theta rad) of the initial particles around the start pose.
    resample_threshold
        Resample when the effective sample size falls below this share of the particles.
    recovery
        (slow, fast) rates of the recovery averages; (0, 0), the default, disables
        recovery (see `ParticleFilter`).
    max_buffer
        Most crowd movements kept for the next measurement update (the newest); bounds
        the work after a long stop, when no update runs. The localizer counts those it
        dropped (`ParticleLocalizer.n_dropped_movements`).
    """

    n_particles: Count = 500
    alpha: tuple[NonNegative, NonNegative, NonNegative, NonNegative] = (0.002, 0.002, 0.002, 0.002)
    update_min_d: NonNegative = 0.25
    update_min_a: NonNegative = 0.2
    init_std: tuple[NonNegative, NonNegative, NonNegative] = (0.3, 0.3, 0.1)
    resample_threshold: Share = 0.5
    recovery: tuple[Share, Share] = (0.0, 0.0)
    max_buffer: Count = 500


@settings
class Fusion:
    """How the fused filter weighs its two models' log-likelihoods.

    The lidar's beams and the crowd's movements are not independent observations (60
    beams along one wall, a group walking together), so summing their log-likelihoods
    lets whichever model is sharpest decide, right or wrong. Each model's log-likelihood
    is therefore tempered on its own, by the largest exponent lambda in (0, 1] with
    which that model alone would keep the effective sample size of the particle weights
    at `min_ess` times its value before the update (adaptive tempering, as in sequential
    Monte Carlo samplers, Jasra et al. 2011); the fused log-likelihood is
    ``lambda_lidar * log p(scan) + lambda_crowd * log p(movements)``. A model that
    carries little information keeps lambda = 1; one that would collapse the particles
    alone is flattened until it no longer can, so neither model can throw away the
    hypotheses the other one supports in one update.

    A flow map also cannot say where inside one of its cells the robot is: a position
    uniform in a cell of side r has a variance of r² / 12 per axis. When the particles'
    position variance is below that (the lidar has placed them within centimetres), the
    flow model's differences between them come from where the cell edges fall, not from
    information, so with `cell_gate` the flow term's exponent is also multiplied by
    ``min(1, variance / (r² / 12))``: it steers a wide cloud fully and a tight one
    hardly at all.

    Attributes
    ----------
    min_ess
        Share of the effective sample size each model may keep at least, in (0, 1]; 0
        turns tempering off (the plain sum, ``lambda = 1``).
    cell_gate
        Scale the flow term by the particles' position variance against the flow map's
        cell (see above).
    """

    min_ess: Share = 0.5
    cell_gate: Flag = True

    def cell_weight(self, covariance: NDArray[np.float64], resolution: float) -> float:
        """The flow term's factor for particles of `covariance` (3, 3) on a flow map of
        cells of `resolution` m: ``min(1, mean position variance / (resolution² / 12))``,
        or 1 without `cell_gate`."""
        if not self.cell_gate:
            return 1.0
        variance = 0.5 * float(covariance[0, 0] + covariance[1, 1])
        return min(1.0, variance / (resolution * resolution / 12.0))

    def temper(
        self, log_weights: NDArray[np.float64], log_likelihood: NDArray[np.float64]
    ) -> float:
        """The exponent lambda in (0, 1] for one model (see the class docstring).

        Parameters
        ----------
        log_weights
            Shape (P,): the particles' current log-weights.
        log_likelihood
            Shape (P,): the model's log-likelihoods, finite.
        """
        if self.min_ess <= 0:
            return 1.0
        target = self.min_ess * _ess(log_weights)
        if _ess(log_weights + log_likelihood) >= target:
            return 1.0
        low, high = 0.0, 1.0  # ESS(low) >= target > ESS(high)
        for _ in range(30):
            mid = 0.5 * (low + high)
            if _ess(log_weights + mid * log_likelihood) >= target:
                low = mid
            else:
                high = mid
        return max(low, 1e-6)


def _ess(log_weights: NDArray[np.float64]) -> float:
    w = np.exp(log_weights - log_weights.max())
    return float(w.sum() ** 2 / np.sum(w * w))


class Localizer(Protocol):
    """What every localization method offers (see the module docstring)."""

    def step(
        self,
        odometry: ArrayLike,
        scan: ArrayLike | None = None,
        movements: ArrayLike | None = None,
        people: ArrayLike | None = None,
    ) -> Estimate:
        """Take one sensor cycle; return the new estimate.

        Parameters
        ----------
        odometry
            Shape (3,): the odometry increment (dx m, dy m, dtheta rad) since the last
            step, in the robot frame of the last step.
        scan
            Shape (B,): lidar ranges, m, or None.
        movements
            Shape (K, 4): crowd movements ``[x, y, l, theta]`` completed since the last
            step, robot frame now; None for none.
        people
            Shape (M, 2): tracked people, robot frame now, m; None for none.
        """
        ...

    @property
    def estimate(self) -> Estimate:
        """The current estimate."""
        ...

    def request_update(self) -> None:
        """Use the next step's readings even if the robot has not moved (for a robot
        standing still to relocalize; a no-op for a method without measurements)."""
        ...


class DeadReckoning:
    """The ``odometry`` method: the odometry increments integrated from the start pose."""

    def __init__(self, start: ArrayLike) -> None:
        self._pose = _pose(start, "start")

    def step(
        self,
        odometry: ArrayLike,
        scan: ArrayLike | None = None,
        movements: ArrayLike | None = None,
        people: ArrayLike | None = None,
    ) -> Estimate:
        """Integrate one increment (see `Localizer.step`; the other readings are unused)."""
        self._pose = _apply_increment(self._pose, _pose(odometry, "odometry"))
        return self.estimate

    @property
    def estimate(self) -> Estimate:
        """The integrated pose; no covariance (NaN)."""
        return Estimate(self._pose.copy(), np.full((3, 3), np.nan))

    def request_update(self) -> None:
        """Nothing to update: dead reckoning has no measurements."""


class ParticleLocalizer:
    """A particle filter with a lidar model, a flow model or both (``amcl``, ``crowd``,
    ``fused``).

    Parameters
    ----------
    start
        Start pose (x, y, theta), world frame; the particles are drawn around it with
        ``config.init_std``.
    config
        Filter settings.
    lidar, flow
        The measurement models (at least one).
    fusion
        How the two models' log-likelihoods are tempered when both are given.
    random_pose
        Sampler for recovery (required when ``config.recovery`` is on).
    seed
        The filter's seed.
    """

    def __init__(
        self,
        start: ArrayLike,
        config: FilterConfig | None = None,
        lidar: LikelihoodFieldModel | None = None,
        flow: FlowMatchingModel | None = None,
        fusion: Fusion | None = None,
        random_pose: PoseSampler | None = None,
        seed: int = 0,
    ) -> None:
        if lidar is None and flow is None:
            raise InputError("a particle localizer needs a lidar model, a flow model or both")
        cfg = config or FilterConfig()
        self.config = cfg
        self.lidar, self.flow = lidar, flow
        self.fusion = fusion or Fusion()
        self.filter = ParticleFilter(
            cfg.n_particles,
            cfg.alpha,
            update_min_d=cfg.update_min_d,
            update_min_a=cfg.update_min_a,
            resample_threshold=cfg.resample_threshold,
            recovery_alpha_slow=cfg.recovery[0],
            recovery_alpha_fast=cfg.recovery[1],
            random_pose=random_pose,
            seed=seed,
        )
        self.filter.initialize(_pose(start, "start"), cfg.init_std)
        # the fused filter's last exponents, one per model with data then (the lidar's first)
        self.last_tempering: tuple[float, ...] = ()
        self.n_dropped_movements = 0  # oldest movements beyond config.max_buffer
        self._odom = np.zeros(3)  # the integrated odometry, in its own frame
        self._buffer = np.zeros((0, 4))  # movements since the last update, odometry frame

    def step(
        self,
        odometry: ArrayLike,
        scan: ArrayLike | None = None,
        movements: ArrayLike | None = None,
        people: ArrayLike | None = None,
    ) -> Estimate:
        """Take one sensor cycle (see `Localizer.step`)."""
        increment = _pose(odometry, "odometry")
        seen = None if movements is None else as_array(movements, "movements", ncols=4)
        if seen is not None and np.any(seen[:, 2] < 0):  # before the buffer holds them
            raise InputError("movements: column l (distance walked) must be >= 0")
        before = self._odom
        self._odom = _apply_increment(before, increment)
        if seen is not None:
            if seen.size and self.flow is not None:  # kept only for a model that scores them
                placed = robot_to_world_observations(seen, self._odom)
                kept = np.concatenate((self._buffer, placed))
                self.n_dropped_movements += max(0, len(kept) - self.config.max_buffer)
                self._buffer = kept[-self.config.max_buffer :]
        pf = self.filter
        pf.predict(before, self._odom)
        if pf.wants_update:
            self._update(scan, people)
        return pf.estimate()

    @property
    def estimate(self) -> Estimate:
        """The filter's estimate."""
        return self.filter.estimate()

    def request_update(self) -> None:
        """Run a measurement update at the next step even if the robot has not moved
        (`ParticleFilter.request_update`), for a robot standing still to relocalize."""
        self.filter.request_update()

    def _update(self, scan: ArrayLike | None, people: ArrayLike | None) -> None:
        pf = self.filter
        # (log-likelihood, observations, is the flow's) of each model with data now
        terms: list[tuple[NDArray[np.float64], float, bool]] = []
        if self.lidar is not None and scan is not None:
            used = self.lidar.usable_beams(scan, people)
            if used.any():
                ll = self.lidar.log_likelihood(pf.particles, scan, people)
                terms.append((ll, float(np.count_nonzero(used)), False))
        if self.flow is not None and len(self._buffer):
            crowd = world_to_robot_observations(self._buffer, self._odom)
            self._buffer = np.zeros((0, 4))
            ll = self.flow.log_likelihood(pf.particles, crowd)
            terms.append((ll, self.flow.effective_count(crowd), True))
        if not terms:
            return
        if self.lidar is None or self.flow is None:
            ll, n, _ = terms[0]
        else:
            # fused: each model is tempered on its own, and the flow's gated by the cell,
            # whether or not the other model has data in this update (`Fusion`)
            lams = [self.fusion.temper(pf.log_weights, t) for t, _, _ in terms]
            for i, (_, _, is_flow) in enumerate(terms):
                if is_flow:
                    lams[i] *= self.fusion.cell_weight(
                        pf.estimate().covariance, self.flow.flow_map.grid.resolution
                    )
            self.last_tempering = tuple(lams)
            # at least one term, so the sum is an array, never its start value 0
            ll = cast(
                "NDArray[np.float64]",
                sum(lam * t for lam, (t, _, _) in zip(lams, terms, strict=True)),
            )
            n = sum(lam * c for lam, (_, c, _) in zip(lams, terms, strict=True))
        pf.update(ll, n_observations=max(1, round(n)))


def make_localizer(
    method: str,
    start: ArrayLike,
    config: FilterConfig | None = None,
    lidar: LikelihoodFieldModel | None = None,
    flow: FlowMatchingModel | None = None,
    fusion: Fusion | None = None,
    random_pose: PoseSampler | None = None,
    seed: int = 0,
) -> DeadReckoning | ParticleLocalizer:
    """Build one of `METHODS` (see the module docstring).

    Raises
    ------
    InputError
        For an unknown method, or a model the method needs and was not given.
    """
    if method not in METHODS:
        raise InputError(f"localizer: expected one of {', '.join(METHODS)}, got {method!r}")
    if method == "odometry":
        return DeadReckoning(start)
    if method in ("amcl", "fused") and lidar is None:
        raise InputError(f"localizer {method!r} needs a lidar model")
    if method in ("crowd", "fused") and flow is None:
        raise InputError(f"localizer {method!r} needs a flow model")
    return ParticleLocalizer(
        start,
        config,
        lidar=lidar if method != "crowd" else None,
        flow=flow if method != "amcl" else None,
        fusion=fusion,
        random_pose=random_pose,
        seed=seed,
    )


def odometry_increment(odom_prev: ArrayLike, odom_now: ArrayLike) -> NDArray[np.float64]:
    """The increment (dx, dy, dtheta) from odometry pose `odom_prev` to `odom_now`,
    in the robot frame at `odom_prev` (the input of `Localizer.step`)."""
    a, b = _pose(odom_prev, "odom_prev"), _pose(odom_now, "odom_now")
    dx, dy = world_to_robot(b[None, :2], a)[0]
    return np.array([dx, dy, wrap_angle(float(b[2] - a[2]))])


def _apply_increment(pose: NDArray[np.float64], inc: NDArray[np.float64]) -> NDArray[np.float64]:
    """`pose` moved by the increment `inc` (the inverse of `odometry_increment`)."""
    x, y = robot_to_world(inc[None, :2], pose)[0]
    return np.array([x, y, wrap_angle(float(pose[2] + inc[2]))])


def _pose(value: ArrayLike, name: str) -> NDArray[np.float64]:
    p = as_array(value, name)
    if p.shape != (3,):
        raise InputError(f"{name}: expected (x, y, theta) of shape (3,), got {p.shape}")
    return p


__all__ = [
    "METHODS",
    "DeadReckoning",
    "FilterConfig",
    "Fusion",
    "Localizer",
    "ParticleLocalizer",
    "make_localizer",
    "odometry_increment",
]
