"""A particle filter for a robot's pose (x, y, theta): augmented Monte Carlo localization.

The filter is sensor-agnostic: `ParticleFilter.predict` moves the particles with the
odometry motion model (`crowdmap.localization.motion`), `ParticleFilter.update` weighs
them with any measurement model's log-likelihoods. As in AMCL:

- odometry is accumulated between updates, and the particles are moved, with motion noise
  drawn once for the whole increment, when the robot has moved `update_min_d` metres or
  turned `update_min_a` radians since the last motion update; a measurement update then
  follows (`ParticleFilter.wants_update`). Applying the noise once per update is what gives
  nav2's ``alpha1..alpha4`` their meaning: the variances scale with the square of each
  increment, so applying them at every 0.1 s step instead would make the spread depend on
  the caller's step rate. Between motion updates `ParticleFilter.estimate` adds the pending
  odometry, without noise, to the particles' mean;
- particles are resampled (low-variance / systematic resampling) when the effective sample
  size drops below `resample_threshold` times the particle count, at the start of the next
  prediction, so that estimates in between use the weighted particles;
- optionally, KLD-sampling adapts the particle count at each resampling to how spread
  the particles are (``kld=(min, max)``);
- short- and long-term averages of the measurement likelihood (`recovery_alpha_fast`,
  `recovery_alpha_slow`) detect a lost or kidnapped robot, and a share
  max(0, 1 - w_fast / w_slow) of the resampled particles is then drawn at random poses.

A measurement of M observations has a likelihood that scales like (per-observation
likelihood)^M, so the recovery averages use the per-observation geometric mean
exp(log_likelihood / M) (pass ``n_observations``): they then compare across steps that saw
different numbers of people, and a kidnapped robot shows up within a few updates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from crowdmap._validation import as_array
from crowdmap.errors import InputError
from crowdmap.geometry import wrap_angle
from crowdmap.grid import Grid
from crowdmap.localization.motion import compose, decompose, sample_motion

#: Draws n random poses, shape (n, 3), for global initialisation and recovery.
PoseSampler = Callable[[int, np.random.Generator], NDArray[np.float64]]


def free_cell_sampler(grid: Grid, free: ArrayLike) -> PoseSampler:
    """A `PoseSampler` uniform over the cells of `grid` where `free` (bool, grid.shape) is
    True (a map's free or walkable cells), with a uniform heading in [-pi, pi)."""
    mask = np.asarray(free, dtype=bool)
    if mask.shape != grid.shape:
        raise InputError(f"free: expected shape {grid.shape} to match the grid, got {mask.shape}")
    cells = np.argwhere(mask)
    if not len(cells):
        raise InputError("free: no free cell to draw poses from")

    def sample(n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        pick = cells[rng.integers(len(cells), size=n)]
        x = grid.origin[0] + (pick[:, 1] + rng.uniform(size=n)) * grid.resolution
        y = grid.origin[1] + (pick[:, 0] + rng.uniform(size=n)) * grid.resolution
        return np.column_stack((x, y, rng.uniform(-np.pi, np.pi, n)))

    return sample


@dataclass(frozen=True)
class Diagnostics:
    """How the filter is doing (`ParticleFilter.diagnostics`).

    Attributes
    ----------
    n_particles
        Current particle count.
    effective_sample_size
        1 / sum(w^2) of the normalised weights.
    position_spread
        Root of the trace of the position covariance, m: grows while no measurement
        comes in, shrinks as the particles agree.
    n_predictions, n_updates, n_rejected
        Motion updates; measurement updates applied; measurements ignored because no
        particle had a finite likelihood (the weights were left as they were).
    predictions_since_update
        Motion updates since the last applied measurement update (long runs mean no
        measurement, no motion, or only rejected ones).
    n_resamples, n_injected
        Resamplings and random particles injected by recovery so far.
    w_fast, w_slow
        Recovery's short- and long-term likelihood averages (0 until the first update
        with recovery on); w_fast / w_slow well below 1 means the robot looks lost.
    off_map
        Share of particles (by weight) outside the extent given to `diagnostics`
        (NaN without one).
    """

    n_particles: int
    effective_sample_size: float
    position_spread: float
    n_predictions: int
    n_updates: int
    n_rejected: int
    predictions_since_update: int
    n_resamples: int
    n_injected: int
    w_fast: float
    w_slow: float
    off_map: float


@dataclass(frozen=True)
class Estimate:
    """The filter's pose estimate.

    Attributes
    ----------
    pose : (3,)
        Weighted mean position and circular mean heading.
    covariance : (3, 3)
        Weighted covariance of (x, y, theta), heading deviations wrapped; NaN where the
        method has no model of its uncertainty (dead reckoning).
    effective_sample_size : float
        1 / sum(w^2) of the particle weights (NaN without particles).
    """

    pose: NDArray[np.float64]
    covariance: NDArray[np.float64]
    effective_sample_size: float = math.nan


class ParticleFilter:
    """Augmented MCL over poses (x, y, theta).

    Parameters
    ----------
    n_particles
        Particle count (the paper's n_p = 500).
    alpha
        Odometry motion-model noise alpha1..alpha4 (nav2 AMCL's meaning and defaults;
        the localizers of `crowdmap.localization.localizer` take theirs from
        `FilterConfig`, whose values were chosen for the simulated robot).
    update_min_d, update_min_a
        Motion (m, rad) accumulated before the particles are moved (with noise) and the
        next measurement update is due (nav2's defaults).
    resample_threshold
        Resample when the effective sample size falls below this share of the particles.
    recovery_alpha_slow, recovery_alpha_fast
        Rates of the long- and short-term likelihood averages, per measurement update;
        both 0 (the default, as in nav2) disable recovery. AMCL suggests 0.001 and 0.1 for
        its 5-10 Hz laser updates; crowd observations complete about once a second, so
        0.01 and 0.2 keep roughly the same time constants in seconds (about 100 s and
        5 s). Its limits: on the ETH/UCY replays recovery fires on ordinary likelihood
        dips and raises the error (``benchmarks/replay_study.py``); after a kidnapping it
        finds the robot again, but slowly, as at most 10 % random particles per update
        cover a large space slowly (``tests/test_localization.py``).
    random_pose
        Sampler of random poses (uniform over the map's free space, say) for recovery and
        global initialisation; required when recovery is on.
    kld
        (min, max) particle counts for KLD-sampling (Fox 2003, as AMCL): at each
        resampling the count adapts to how spread the particles are, between these bounds
        (nav2: 500, 2000). While every draw falls in one bin the bound is undefined (it
        needs two bins) and the count stops at min, as in Fox's algorithm; AMCL's
        ``pf_resample_limit`` draws max then. None keeps `n_particles` fixed.
    kld_err, kld_z
        KLD-sampling's error bound and z (nav2's pf_err 0.05 and pf_z 0.99; like AMCL,
        pf_z enters the bound directly as the normal quantile z). Bins are 0.5 m x 0.5 m
        x 10 degrees, as in AMCL.
    max_injection
        Largest share of particles replaced by random ones at one resampling. Without a
        cap the random particles drag the likelihood average down, which asks for more of
        them: in the kidnapping tests the filter then never settled again.
    seed
        Seed of every random draw.
    """

    def __init__(
        self,
        n_particles: int = 500,
        alpha: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.2),
        update_min_d: float = 0.25,
        update_min_a: float = 0.2,
        resample_threshold: float = 0.5,
        recovery_alpha_slow: float = 0.0,
        recovery_alpha_fast: float = 0.0,
        random_pose: PoseSampler | None = None,
        max_injection: float = 0.1,
        kld: tuple[int, int] | None = None,
        kld_err: float = 0.05,
        kld_z: float = 0.99,
        seed: int = 0,
    ) -> None:
        if int(n_particles) != n_particles or n_particles < 1:
            raise InputError(f"n_particles: expected an integer >= 1, got {n_particles!r}")
        if len(alpha) != 4 or any(not np.isfinite(a) or a < 0 for a in alpha):
            raise InputError(f"alpha: expected four noise values >= 0, got {alpha!r}")
        for name, value in (("update_min_d", update_min_d), ("update_min_a", update_min_a)):
            if not (np.isfinite(value) and value >= 0):
                raise InputError(f"{name}: expected a value >= 0, got {value!r}")
        if not 0.0 <= resample_threshold <= 1.0:
            raise InputError(f"resample_threshold: expected [0, 1], got {resample_threshold!r}")
        if not 0.0 <= recovery_alpha_slow < recovery_alpha_fast <= 1.0 and not (
            recovery_alpha_slow == recovery_alpha_fast == 0.0
        ):
            raise InputError(
                "recovery_alpha_slow, recovery_alpha_fast: expected 0 <= slow < fast <= 1 "
                f"(or both 0), got {recovery_alpha_slow!r}, {recovery_alpha_fast!r}"
            )
        self.recovery = recovery_alpha_fast > 0
        if self.recovery and random_pose is None:
            raise InputError("random_pose: recovery needs a sampler of random poses")
        self.n_particles = int(n_particles)
        a1, a2, a3, a4 = (float(a) for a in alpha)
        self.alpha = (a1, a2, a3, a4)
        self.update_min_d, self.update_min_a = float(update_min_d), float(update_min_a)
        self.resample_threshold = float(resample_threshold)
        self.alpha_slow, self.alpha_fast = float(recovery_alpha_slow), float(recovery_alpha_fast)
        self.random_pose = random_pose
        if not 0.0 <= max_injection <= 1.0:
            raise InputError(f"max_injection: expected a share in [0, 1], got {max_injection!r}")
        self.max_injection = float(max_injection)
        if kld is not None:
            low, high = (int(v) for v in kld)
            if not 1 <= low <= high:
                raise InputError(f"kld: expected (min, max) with 1 <= min <= max, got {kld!r}")
            if not (0 < kld_err < 1 and kld_z > 0):
                raise InputError(f"kld_err, kld_z: expected (0, 1) and > 0, got {kld_err}, {kld_z}")
            n_particles = min(max(int(n_particles), low), high)
        self.kld = None if kld is None else (low, high)
        self.kld_err, self.kld_z = float(kld_err), float(kld_z)
        self.n_particles = int(n_particles)
        self.rng = np.random.default_rng(seed)
        self.particles = np.zeros((self.n_particles, 3))
        self.log_weights = np.zeros(self.n_particles)
        self._fresh = np.zeros(self.n_particles, dtype=bool)  # injected at the last resampling
        self.w_slow = self.w_fast = 0.0
        self._moved_d = self._moved_a = 0.0
        # odometry accumulated in the filter's own frame, and where the particles last moved
        self._odom = np.zeros(3)
        self._odom_applied = np.zeros(3)
        self._motion_due = False
        self._update_requested = False
        self._resample_pending = False
        self.n_updates = self.n_resamples = self.n_injected = 0
        self.n_predictions = self.n_rejected = self.predictions_since_update = 0

    # ------------------------------------------------------------- initialise

    def initialize(self, pose: ArrayLike, std: ArrayLike = (0.5, 0.5, 0.2)) -> None:
        """Particles around a known pose: Gaussian with `std` (m, m, rad) per axis."""
        p = as_array(pose, "pose")
        sd = as_array(std, "std")
        if p.shape != (3,) or sd.shape != (3,) or np.any(sd < 0):
            raise InputError("pose, std: expected (x, y, theta) and three std values >= 0")
        self.particles = p + self.rng.standard_normal((self.n_particles, 3)) * sd
        self.particles[:, 2] = wrap_angle(self.particles[:, 2])
        self._restart()

    def initialize_global(self) -> None:
        """Particles spread over the map with `random_pose` (global localization)."""
        if self.random_pose is None:
            raise InputError("random_pose: global initialisation needs a pose sampler")
        self.particles = self.random_pose(self.n_particles, self.rng)
        self._restart()

    def _restart(self) -> None:
        """Equal weights, nothing pending: the particles are where the robot is now."""
        self.log_weights = np.zeros(self.n_particles)
        self._resample_pending = self._motion_due = False
        self._odom_applied = self._odom.copy()
        self._moved_d = self._moved_a = 0.0

    # ------------------------------------------------------------------ steps

    def predict(self, odom_prev: ArrayLike, odom_now: ArrayLike) -> None:
        """Take the odometry increment ``odom_prev -> odom_now`` (poses in any one frame:
        only the relative motion is used).

        Resamples first if the last update asked for it. The increment is accumulated;
        once the accumulated motion reaches `update_min_d` or `update_min_a`, every
        particle is moved by it, with the motion noise drawn once, and `wants_update`
        turns True until the next call.
        """
        if self._resample_pending:
            self._resample()
        prev = as_array(odom_prev, "odom_prev")
        now = as_array(odom_now, "odom_now")
        if prev.shape != (3,) or now.shape != (3,):
            raise InputError("odom_prev, odom_now: expected poses (x, y, theta) of shape (3,)")
        rot1, trans, rot2 = decompose(prev, now)
        self._odom = compose(self._odom, rot1, trans, rot2)
        self._moved_d += float(trans)
        self._moved_a += abs(float(wrap_angle(rot1 + rot2)))
        self.n_predictions += 1
        self.predictions_since_update += 1
        self._motion_due = (
            self._update_requested
            or self._moved_d >= self.update_min_d
            or self._moved_a >= self.update_min_a
        )
        self._update_requested = False
        if self._motion_due:
            self.particles = sample_motion(
                self.particles, self._odom_applied, self._odom, self.alpha, self.rng
            )
            self._odom_applied = self._odom.copy()
            self._moved_d = self._moved_a = 0.0

    def request_update(self) -> None:
        """Make the next `predict` apply the motion so far and ask for a measurement
        update even if the robot has not moved `update_min_d` / `update_min_a` (nav2
        AMCL's ``request_nomotion_update``: a robot standing still to relocalize)."""
        self._update_requested = True

    @property
    def wants_update(self) -> bool:
        """Whether the last `predict` moved the particles: a measurement update is due,
        and the particles are where the robot is now."""
        return self._motion_due

    def update(self, log_likelihood: NDArray[np.float64], n_observations: int = 1) -> None:
        """Weigh the particles by a measurement's log-likelihoods, shape (P,); resample
        (with random injection when the robot seems lost) if the weights degenerate.

        Parameters
        ----------
        log_likelihood
            Shape (P,): log p(measurement | particle).
        n_observations
            How many independent observations the measurement combines (for the recovery
            averages, see the module docstring).

        Notes
        -----
        Non-finite log-likelihoods count as the lowest finite one: an all-impossible
        measurement leaves the weights as they were instead of producing NaN.
        """
        if self._moved_d > 0 or self._moved_a > 0:
            raise InputError(
                "update: the particles lag the odometry by "
                f"{self._moved_d:.3g} m / {self._moved_a:.3g} rad; update only when "
                "wants_update is True (or set update_min_d = update_min_a = 0)"
            )
        ll = np.asarray(log_likelihood, dtype=np.float64)
        if ll.shape != (self.n_particles,):
            raise InputError(
                f"log_likelihood: expected shape ({self.n_particles},), got {ll.shape}"
            )
        finite = np.isfinite(ll)
        if not finite.any():
            self.n_rejected += 1
            return
        ll = np.where(finite, ll, ll[finite].min())
        self._motion_due = False
        self.n_updates += 1
        self.predictions_since_update = 0
        # Weighted mean per-observation likelihood (AMCL's w_avg), in log space, over the
        # particles that were not just injected: random particles explain the data badly
        # by design, and counting them pulls the short-term average below the long-term
        # one, which asks for more of them (a kidnapped robot is then found later).
        fresh = self._fresh
        mixed = fresh.shape == ll.shape and fresh.any() and not fresh.all()
        old = ~fresh if mixed else slice(None)
        w = _normalised(self.log_weights[old])
        per_obs = ll[old] / max(int(n_observations), 1)
        log_avg = float(logsumexp(per_obs + np.log(np.maximum(w, 1e-300))))
        avg = float(np.exp(np.clip(log_avg, -700.0, 700.0)))
        if self.recovery:
            self.w_slow = (
                avg if self.w_slow == 0 else self.w_slow + self.alpha_slow * (avg - self.w_slow)
            )
            self.w_fast = (
                avg if self.w_fast == 0 else self.w_fast + self.alpha_fast * (avg - self.w_fast)
            )
        self._fresh = np.zeros(self.n_particles, dtype=bool)
        self.log_weights = self.log_weights + ll
        self.log_weights -= self.log_weights.max()
        # Resample at the next prediction, not now: the estimate until then comes from
        # weighted particles, in which freshly injected random ones weigh nothing.
        self._resample_pending = (
            self.effective_sample_size < self.resample_threshold * self.n_particles
        )

    @property
    def weights(self) -> NDArray[np.float64]:
        """Normalised weights, shape (P,)."""
        return _normalised(self.log_weights)

    @property
    def effective_sample_size(self) -> float:
        """1 / sum(w^2) of the normalised weights."""
        w = self.weights
        return float(1.0 / np.sum(w * w))

    def _resample(self) -> None:
        # KLD picks the new count first; its draws are i.i.d., so dropping the last ones
        # for injection is unbiased. Systematic resampling spreads its draws over the
        # particle order, so it draws exactly the number kept.
        index = self._kld_sample() if self.kld is not None else None
        n = self.n_particles if index is None else index.size
        inject = 0
        if self.recovery and self.w_slow > 0:
            share = min(max(0.0, 1.0 - self.w_fast / self.w_slow), self.max_injection)
            inject = int(self.rng.binomial(n, share))
        keep = n - inject
        if index is None:
            positions = (self.rng.uniform() + np.arange(keep)) / max(keep, 1)
            cumulative = np.cumsum(self.weights)
            index = np.minimum(np.searchsorted(cumulative, positions), self.n_particles - 1)
        particles = self.particles[index[:keep]]
        if inject:
            assert self.random_pose is not None
            # Unlike AMCL, the averages are not reset after injecting (Thrun et al.'s
            # Augmented_MCL does not either): injection goes on while the robot stays lost.
            # With AMCL's reset, a kidnapped robot in the tests got one small batch of
            # random particles and stayed lost.
            particles = np.vstack((particles, self.random_pose(inject, self.rng)))
        self.particles = particles
        self.n_particles = n
        self.log_weights = np.zeros(n)
        self._fresh = np.arange(n) >= keep
        self._resample_pending = False
        self.n_resamples += 1
        self.n_injected += inject

    def _kld_sample(self) -> NDArray[np.int64]:
        """Indices drawn (i.i.d. by weight) until the KLD bound for the bins they cover."""
        assert self.kld is not None
        low, high = self.kld
        index = self.rng.choice(self.n_particles, size=high, p=self.weights)
        drawn = self.particles[index]
        bins = np.column_stack(
            (
                np.floor(drawn[:, 0] / 0.5),
                np.floor(drawn[:, 1] / 0.5),
                np.floor(drawn[:, 2] / np.deg2rad(10.0)),
            )
        ).astype(np.int64)
        _, first = np.unique(bins, axis=0, return_index=True)
        is_new = np.zeros(high, dtype=np.int64)
        is_new[first] = 1
        k = np.cumsum(is_new).astype(np.float64)
        km1 = np.maximum(k - 1.0, 1.0)
        a = 2.0 / (9.0 * km1)
        bound = km1 / (2.0 * self.kld_err) * (1.0 - a + np.sqrt(a) * self.kld_z) ** 3
        bound = np.where(k > 1, bound, low)
        count = np.arange(1, high + 1)
        enough = np.flatnonzero((count >= bound) & (count >= low))
        n = int(count[enough[0]]) if enough.size else high
        return index[:n]

    # --------------------------------------------------------------- estimate

    def diagnostics(self, extent: tuple[float, float, float, float] | None = None) -> Diagnostics:
        """Counters and health of the filter (see `Diagnostics`); `extent`
        (xmin, ymin, xmax, ymax) m, say the map's, gives the share of particles off it."""
        w = self.weights
        est = self.estimate()
        off = math.nan
        if extent is not None:
            x0, y0, x1, y1 = extent
            x, y = self.particles[:, 0], self.particles[:, 1]
            off = float(w[(x < x0) | (x > x1) | (y < y0) | (y > y1)].sum())
        return Diagnostics(
            n_particles=self.n_particles,
            effective_sample_size=self.effective_sample_size,
            position_spread=float(np.sqrt(max(np.trace(est.covariance[:2, :2]), 0.0))),
            n_predictions=self.n_predictions,
            n_updates=self.n_updates,
            n_rejected=self.n_rejected,
            predictions_since_update=self.predictions_since_update,
            n_resamples=self.n_resamples,
            n_injected=self.n_injected,
            w_fast=self.w_fast,
            w_slow=self.w_slow,
            off_map=off,
        )

    def estimate(self) -> Estimate:
        """Weighted mean pose (circular mean heading) and covariance, with the odometry
        accumulated since the particles last moved added to the mean (without noise)."""
        w = self.weights
        x, y = w @ self.particles[:, 0], w @ self.particles[:, 1]
        heading = float(
            np.arctan2(w @ np.sin(self.particles[:, 2]), w @ np.cos(self.particles[:, 2]))
        )
        mean = np.array([x, y, heading])
        d = self.particles - mean
        d[:, 2] = wrap_angle(d[:, 2])
        covariance = (d * w[:, None]).T @ d
        if self._moved_d > 0 or self._moved_a > 0:
            mean = compose(mean, *decompose(self._odom_applied, self._odom))
        return Estimate(mean, covariance, float(1.0 / np.sum(w * w)))


def _normalised(log_weights: NDArray[np.float64]) -> NDArray[np.float64]:
    w = np.exp(log_weights - log_weights.max())
    normalised: NDArray[np.float64] = w / w.sum()
    return normalised
