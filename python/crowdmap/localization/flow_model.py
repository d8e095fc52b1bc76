"""The flow-matching measurement model: how well observed crowd motion fits a pose.

Each observed movement [x, y, l, theta] (robot frame; l metres walked over the tracker's
window of ``dt`` seconds, so l / dt is the speed the map's m/s are compared with) is moved
into the world by a particle's pose (x_p, y_p, theta_p): start x_p + R(theta_p) (x, y),
direction phi = theta + theta_p. Three scores, chosen by ``score``:

``"mixture"`` (default): a likelihood ratio against a reference model. With start cell c,

- c off the map, or never watched: log-ratio ``unwatched`` (default -1). "Watched"
  means coverage > 0 or cell_count > 0; with unknown coverage (NaN, format-1 maps or a
  mapper never told what it watched), cell_count > 0. The map knows nothing there, so 0
  (neutral) would be the textbook choice, but then a particle that puts every movement
  off the map scores 0 and beats every on-map particle whose movements fit the map less
  than p_ref does: particles escape the map. With 0, global localization and kidnap
  recovery on a 20 x 20 m synthetic field failed (tests/test_localization.py), and on the
  ETH/UCY replays (``benchmarks/replay_study.py``, seeds 10 and 11, not the reported
  ones) the error was higher on hotel and zara01 than with -1 and equal on zara02;
- otherwise log-ratio = log[(1 - eps) rho_c p_c(l, phi) + eps p_ref(l, phi)] - log p_ref(l, phi)

  where p_c is the cell's (speed, direction) density (`FlowMap.log_density`: its modes'
  von Mises x truncated-normal mixture, or p_ref in a watched cell without modes), p_ref
  the fallback (uniform direction x the map-wide speed distribution,
  `FlowMap.reference_log_density`), eps = ``floor`` the robust floor (an odd pedestrian
  costs a particle at most log(eps)), and rho_c = 1 by default: a movement is scored by
  how its speed and direction fit the cell it starts in, given that someone walked
  there. With ``presence=True``, rho_c is the presence ratio, which also scores how many
  people the map expects in the cell. That suits a map from a sensor that sees everyone
  in view (a fixed camera); it is off by default because a robot's own map measures it
  badly: its tracker completes a movement only when it sees the person for the whole
  window, which it does more often close by and with few people in the way, so the rate
  a cell records (movements per second it was in range) follows the robot's mapping route
  and the crowd's occlusion as much as the crowd.
  ``benchmarks/presence_bias.py`` compares it with the rate of every pedestrian in the
  same mapping run: the ratio falls with the cell's distance from the route and with the
  crowd's density (see the README, "A flow model that does not count heads"). The
  presence ratio is rho_c = (n_c + a) / (E_c + a), with n_c = cell_count, a = ``presence_prior``
  pseudo-observations and E_c the count the cell would have at the map-wide rate:
  E_c = lambda T_c for a cell watched T_c > 0 seconds (lambda = sum n / sum T over such
  cells), E_c = n_c (rho = 1) for a cell with observations but no recorded watch time,
  and with unknown coverage E_c = the mean n_c over cells with observations (all assumed
  watched equally long). With it, a cell watched long with nobody in it scores log(eps +
  (1 - eps) a / (E_c + a)) < 0, low but finite, and a busy cell more than a quiet one.
  Movements slower than ``min_speed`` (the mapper's; their direction is noise and the
  modes never saw them) are scored by presence only: p_c = p_ref (so by default they
  score 0 in a watched cell).

  Tempering: movements of a group walking together are not independent evidence. The
  batch's movements are linked when their starts are within ``group_radius`` m and their
  velocities (l cos theta, l sin theta) within ``group_speed`` m/s; each connected group
  counts once. Nor are one walker's successive movements: a tracker reports each person's
  movement once per 1 s window, but a walker keeps heading and speed for several seconds,
  so a T-second walk through the map is T movements and about T / ``persistence``
  independent pieces of evidence. n_eff = groups / ``persistence`` (`effective_count`,
  particle-independent), and the summed log-ratios are multiplied by n_eff / M. With a
  window of ``dt`` seconds each movement covers dt seconds of walking: n_eff = groups x
  min(1, dt / ``persistence``).

``"calibrated"``: each movement's direction against its start cell's nearest mode with the
paper's q_hat = (pi - theta_m) / pi (`crowdmap.metrics`), scored s = q_hat / E[q_hat],
where E[q_hat] is the cell's expected q_hat for a uniformly random direction (0.5 for one
direction, 0.75 for two opposite ones, ... computed from the gaps between the cell's
directions). Every mapped cell then averages 1 for random motion, whatever its number of
directions. The paper's score instead divides q_hat by 1 + (n - 1) gamma, which makes any
multi-direction cell score below a one-direction cell whatever the observed direction.

``"paper"``: s = q = q_hat / (1 + (n - 1) gamma): the literal score.

For those two, a movement starting in a cell without directions, or off the map, scores
`empty` (default 0): people were never seen walking there, so a particle that puts them
there is unlikely. On the ETH/UCY replays (``benchmarks/replay_study.py``), a neutral
empty score (1) let particles drift off the mapped area and lost to odometry everywhere,
while 0 gave the lowest errors of the settings tried. Per observation their likelihood is
a mixture with a uniform floor, p = floor + (1 - floor) * s, so one odd pedestrian
(someone walking against the flow) can lower a good particle's weight but never zero it;
a particle's log-likelihood is the sum of log p over the observations. ``floor=0`` with
``score="paper"`` is the naive product of q.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import i0e, log_ndtr

from crowdmap import _core
from crowdmap._validation import as_array
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap, _filled, require_flow_map

SCORES = ("mixture", "calibrated", "paper")
#: ``floor`` when none is given: eps of the mixture score, the uniform weight of the others.
DEFAULT_FLOOR = {"mixture": 0.1, "calibrated": 0.2, "paper": 0.2}


def expected_q_hat(mode_angle: ArrayLike) -> NDArray[np.float64]:
    """E[q_hat] of a uniformly random direction against each cell's directions.

    For directions splitting the circle into gaps g_i, a random direction in gap i is on
    average g_i / 4 from the nearest direction, so E[theta_m] = sum g_i^2 / (8 pi) and
    E[q_hat] = 1 - E[theta_m] / pi.

    Parameters
    ----------
    mode_angle
        Shape (..., K), radians, NaN where absent.

    Returns
    -------
    ndarray, shape (...)
        In [0.5, 1); NaN where a cell has no direction.
    """
    a = np.sort(np.asarray(mode_angle, dtype=np.float64), axis=-1)  # NaN sort last
    n = np.sum(~np.isnan(a), axis=-1)
    first = np.nan_to_num(a[..., 0])
    last = np.nan_to_num(np.take_along_axis(a, np.maximum(n - 1, 0)[..., None], axis=-1)[..., 0])
    gaps = np.nan_to_num(np.diff(a, axis=-1))  # gaps next to an absent slot count 0
    wrap = 2 * np.pi - (last - first)
    total = np.sum(gaps**2, axis=-1) + wrap**2
    out = 1.0 - total / (8 * np.pi**2)
    return np.where(n > 0, out, np.nan)


class FlowMatchingModel:
    """Log-likelihood of robot-frame crowd observations for particle poses.

    Parameters
    ----------
    flow_map
        The crowd-flow map (world frame).
    score
        ``"mixture"`` (default), ``"calibrated"`` or ``"paper"`` (see the module docstring).
    floor
        ``"mixture"``: eps in (0, 1), the reference model's share (default 0.1); the
        others: weight of the uniform component in [0, 1) (default 0.2).
    gamma
        The paper's penalty per extra direction (used by ``"paper"``).
    empty
        Score s of a start in a cell without directions or off the map (``"calibrated"``
        and ``"paper"``; 1 would be neutral for ``"calibrated"``).
    presence
        ``"mixture"``: weigh each cell by the presence ratio rho_c (how many movements it
        recorded per second watched against the map-wide rate) instead of 1 (see the
        module docstring for why it is off by default).
    presence_prior
        ``"mixture"``, with `presence`: a, pseudo-observations smoothing the presence
        ratio, > 0.
    group_radius, group_speed
        ``"mixture"``: movements whose starts are within `group_radius` m and velocities
        within `group_speed` m/s are one group for n_eff (0 for either: n_eff = M).
    persistence
        ``"mixture"``: how long a walker keeps its heading and speed, s, >= 1 (the
        movements' window): each movement counts 1 / persistence (see the module
        docstring). The default, 4, was chosen among 1, 2 and 4 on the tuning seeds
        100-109 of the three scenes, never on the seeds the README reports.
    min_speed
        ``"mixture"``: movements slower than this, m/s, are scored by presence only;
        None takes the mapper's ``min_speed`` from the map's metadata (0 if absent).
    unwatched
        ``"mixture"``: log-ratio of a movement off the map or in a never-watched cell, in
        [log(floor), 0]; 0 is neutral, -1 (default) keeps particles on the map (see the
        module docstring).
    dt
        Seconds of the tracker's window over which each observed movement's l was walked
        (the ``dt`` of `crowdmap.observations.LocalObservations`; default 1): l / dt is
        compared with the map's speeds (m/s) and `min_speed`, and each movement counts
        min(1, dt / `persistence`) of a walker's evidence.
    """

    def __init__(
        self,
        flow_map: FlowMap,
        score: str = "mixture",
        floor: float | None = None,
        gamma: float = 0.5,
        empty: float = 0.0,
        presence: bool = False,
        presence_prior: float = 5.0,
        group_radius: float = 1.0,
        group_speed: float = 0.3,
        persistence: float = 4.0,
        min_speed: float | None = None,
        unwatched: float = -1.0,
        dt: float = 1.0,
    ) -> None:
        require_flow_map(flow_map)
        if score not in SCORES:
            raise InputError(f"score: expected one of {', '.join(SCORES)}, got {score!r}")
        floor = DEFAULT_FLOOR[score] if floor is None else floor
        if score == "mixture" and not 0.0 < floor < 1.0:
            raise InputError(f"floor: expected eps in (0, 1) for score 'mixture', got {floor!r}")
        if not 0.0 <= floor < 1.0:
            raise InputError(f"floor: expected a weight in [0, 1), got {floor!r}")
        if not (np.isfinite(gamma) and gamma >= 0):
            raise InputError(f"gamma: expected a number >= 0, got {gamma!r}")
        for name, value in (("group_radius", group_radius), ("group_speed", group_speed)):
            if not (np.isfinite(value) and value >= 0):
                raise InputError(f"{name}: expected a number >= 0, got {value!r}")
        if not (np.isfinite(persistence) and persistence >= 1):
            raise InputError(f"persistence: expected a time >= 1 s, got {persistence!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"dt: expected the movements' window in seconds > 0, got {dt!r}")
        if not (np.isfinite(presence_prior) and presence_prior > 0):
            raise InputError(f"presence_prior: expected a number > 0, got {presence_prior!r}")
        if min_speed is None:
            params = flow_map.meta.get("crowdmap_mapper", {})
            min_speed = float(params.get("min_speed", 0.0)) if isinstance(params, dict) else 0.0
        if not (np.isfinite(min_speed) and min_speed >= 0):
            raise InputError(f"min_speed: expected a speed >= 0 m/s, got {min_speed!r}")
        self.flow_map = flow_map
        self.score = score
        self.floor = float(floor)
        self.gamma = float(gamma)
        self.empty = float(empty)
        self.presence = bool(presence)
        self.presence_prior = float(presence_prior)
        self.group_radius = float(group_radius)
        self.group_speed = float(group_speed)
        self.persistence = float(persistence)
        self.dt = float(dt)
        self.min_speed = float(min_speed)
        if score == "mixture" and not np.log(self.floor) <= unwatched <= 0.0:
            raise InputError(
                f"unwatched: expected a log-ratio in [log(floor), 0], got {unwatched!r}"
            )
        self.unwatched = float(unwatched)
        if not (np.isfinite(self.empty) and self.empty >= 0):
            raise InputError(f"empty: expected a score >= 0, got {empty!r}")
        if score == "mixture":
            self._prepare_mixture()
            return
        # The kernel's inputs, made once: the modes, and per cell the factor turning
        # pi - (angle to the nearest mode) into s (any finite value in empty cells).
        self._kernel_angles = np.ascontiguousarray(flow_map.mode_angle, dtype=np.float64)
        if score == "calibrated":
            norm = np.nan_to_num(expected_q_hat(flow_map.mode_angle), nan=1.0)
        else:
            n = np.sum(~np.isnan(flow_map.mode_angle), axis=-1)
            norm = 1.0 + (np.maximum(n, 1) - 1.0) * self.gamma
        self._kernel_scale = np.ascontiguousarray(1.0 / (np.pi * norm))

    # ------------------------------------------------------------ mixture

    @property
    def presence_ratio(self) -> NDArray[np.float64]:
        """rho_c per cell, shape (rows, cols): the presence ratio with `presence`, else 1;
        NaN where never watched (``"mixture"``)."""
        return self._rho

    def _prepare_mixture(self) -> None:
        fm = self.flow_map
        self._rho = self._presence_ratio() if self.presence else np.where(fm.watched, 1.0, np.nan)
        self._presence = np.ascontiguousarray(
            np.where(fm.watched, (1.0 - self.floor) * np.nan_to_num(self._rho), -1.0)
        )
        self._prepare_modes()

    def _presence_ratio(self) -> NDArray[np.float64]:
        """rho_c = (n_c + a) / (E_c + a) per watched cell, NaN elsewhere (module docstring)."""
        fm = self.flow_map
        n = fm.cell_count.astype(np.float64)
        t = _filled(fm.coverage)
        known = np.isfinite(t)
        timed = known & (t > 0)
        a = self.presence_prior
        watched = fm.watched
        if np.any(known):
            lam = float(np.sum(n[timed]) / np.sum(t[timed])) if np.any(timed) else 0.0
            expected = np.where(timed, lam * np.where(timed, t, 0.0), n)
        else:
            expected = np.full(n.shape, float(np.mean(n[watched])) if np.any(watched) else 0.0)
        ratio: NDArray[np.float64] = np.where(watched, (n + a) / (expected + a), np.nan)
        return ratio

    def _prepare_modes(self) -> None:
        fm = self.flow_map
        # The modes a cell's density uses (those with a speed and a positive weight),
        # packed first, with their constant terms folded in (see src/flow.rs MixtureMode).
        w = fm.mode_weight
        usable = ~np.isnan(fm.mode_angle) & np.isfinite(fm.mode_speed) & (w > 0)
        order = np.argsort(~usable, axis=2, kind="stable")

        def take(arr: NDArray[Any]) -> NDArray[Any]:
            return np.take_along_axis(arr, order, axis=2)

        ok = take(usable)
        mu, kappa = take(np.nan_to_num(fm.mode_angle)), take(np.nan_to_num(_filled(fm.mode_kappa)))
        s = take(np.nan_to_num(fm.mode_speed))
        sd = np.where(ok, take(np.nan_to_num(_filled(fm.mode_speed_std), nan=1.0)), 1.0)
        with np.errstate(divide="ignore"):
            log_w = np.log(np.where(ok, take(np.nan_to_num(w)), 1.0))
        const = (
            log_w
            - kappa
            - np.log(2 * np.pi * i0e(kappa))
            - np.log(sd)
            - 0.5 * np.log(2 * np.pi)
            - log_ndtr(s / sd)
        )
        modes = np.stack((np.cos(mu), np.sin(mu), kappa, const, s, 0.5 / sd**2), axis=-1)
        self._modes = np.ascontiguousarray(np.where(ok[..., None], modes, 0.0))
        # p_ref's truncated normal: mean, std and -log of its normaliser times 1 / (2 pi)
        mean, std = fm.reference_speed()
        const = np.log(std) + 0.5 * np.log(2 * np.pi) + log_ndtr(mean / std) + np.log(2 * np.pi)
        self._ref = (mean, std, float(const))
        self._n_modes = np.ascontiguousarray(np.sum(ok, axis=2).astype(np.int64))

    def effective_count(self, observations: ArrayLike) -> float:
        """n_eff of a batch of movements: its number of groups over `persistence` (see
        the module docstring).

        Two movements are linked when their starts are within `group_radius` m and their
        velocities (l cos theta, l sin theta) within `group_speed` m/s; a group is a
        connected set of links (single linkage). Frame-independent (distances between
        robot-frame vectors), so the same for every particle.

        Parameters
        ----------
        observations
            Shape (M, 4): [x, y, l, theta], robot frame.

        Returns
        -------
        float
            In [1, M] x min(1, dt / persistence) (0 for M = 0); M x min(1, dt /
            persistence) when `group_radius` or `group_speed` is 0.
        """
        return self._effective(self._speeds(as_array(observations, "observations", ncols=4)))

    def _effective(self, obs: NDArray[np.float64]) -> float:
        """`effective_count` of movements whose column l is already a speed (`_speeds`)."""
        m = obs.shape[0]
        # movements per independent piece of a walker's evidence (persistence with dt = 1)
        per = max(1.0, self.persistence / self.dt)
        if m <= 1 or self.group_radius == 0 or self.group_speed == 0:
            return float(m / per)
        # single-linkage groups by union-find in the Rust core (numpy took 0.1 ms for 30)
        groups = _core.flow_group_count(obs, self.group_radius, self.group_speed)
        return float(groups) / per

    def _speeds(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """`obs` (M, 4) with column l turned into a speed, l / `dt` (m/s)."""
        if self.dt == 1.0:
            return obs
        out = obs.copy()
        out[:, 2] /= self.dt
        return out

    def _neg_log_ref(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """-log p_ref per observation, NaN for movements scored by presence only (the
        formula of `FlowMap.reference_log_density`, with the map's constants cached)."""
        mean, std, const = self._ref
        z = (obs[:, 2] - mean) / std
        return np.where(obs[:, 2] < self.min_speed, np.nan, 0.5 * z * z + const)

    # ------------------------------------------------------------ scoring

    def log_likelihood(self, poses: ArrayLike, observations: ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood (``"mixture"``: tempered log likelihood ratio) of the observations,
        for every pose.

        Parameters
        ----------
        poses
            Shape (P, 3): particle poses (x, y, theta), world frame.
        observations
            Shape (M, 4): [x, y, l, theta] in the robot frame.

        Returns
        -------
        ndarray, shape (P,)
            Finite (0 for M = 0).
        """
        p = as_array(poses, "poses", ncols=3)
        obs = as_array(observations, "observations", ncols=4)
        if obs.shape[0] == 0:
            return np.zeros(p.shape[0])
        if np.any(obs[:, 2] < 0):
            raise InputError("observations: column l (distance walked) must be >= 0")
        obs = self._speeds(obs)
        grid = self.flow_map.grid
        if self.score == "mixture":
            # One pass over particles x observations x modes in the Rust core, without a
            # trig call per particle-observation.
            total = _core.flow_mixture_log_likelihood(
                p,
                obs,
                self._neg_log_ref(obs),
                grid.origin,
                grid.resolution,
                self._modes,
                self._n_modes,
                self._presence,
                self.floor,
                self.unwatched,
            )
            scaled: NDArray[np.float64] = total * (self._effective(obs) / obs.shape[0])
            return scaled
        # One pass over particles x observations x modes in the Rust core: the numpy
        # version needed (P, M, K) temporaries and took 2.7 ms for 500 x 30 (the target is
        # 0.2 ms) and 0.85 s for 100,000 particles (benchmarks/localizer_update.py).
        return _core.flow_log_likelihood(
            p,
            obs,
            grid.origin,
            grid.resolution,
            self._kernel_angles,
            self._kernel_scale,
            self.floor,
            self.empty,
            _LOG_TINY,
        )


# log p never goes below this (a zero likelihood from the naive product would otherwise make
# every weight zero); far below any real score.
_LOG_TINY = -50.0
