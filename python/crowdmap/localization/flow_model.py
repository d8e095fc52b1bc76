"""The flow-matching measurement model: how well observed crowd motion fits a pose.

Each observed movement [x, y, l, theta] (robot frame) is moved into the world by a
particle's pose; the cell it starts in scores its direction against the cell's flow
directions with the paper's q_hat = (pi - theta_m) / pi (`crowdmap.metrics`).

Two scores, chosen by ``score``:

- ``"calibrated"`` (default): s = q_hat / E[q_hat], where E[q_hat] is the cell's expected
  q_hat for a uniformly random direction (0.5 for one direction, 0.75 for two opposite
  ones, ... computed from the gaps between the cell's directions). Every mapped cell then
  averages 1 for random motion, whatever its number of directions. The paper's score
  instead divides q_hat by 1 + (n - 1) gamma, which makes any multi-direction cell score
  below a one-direction cell whatever the observed direction.
- ``"paper"``: s = q = q_hat / (1 + (n - 1) gamma): the literal score.

A movement starting in a cell without directions, or off the map, scores `empty`
(default 0): people were never seen walking there, so a particle that puts them there is
unlikely. Measured on the ETH/UCY replays (``benchmarks/replay_study.py``), a neutral
empty score (1) let particles drift off the mapped area and lost to odometry everywhere
(RMSE 1.7-2.0 m against 1.1-1.4 m), while 0 gave the lowest errors of the settings tried.

Per observation the likelihood is a mixture with a uniform floor,
p = floor + (1 - floor) * s, so one odd pedestrian (someone walking against the flow) can
lower a good particle's weight but never zero it; a particle's log-likelihood is the sum of
log p over the observations. ``floor=0`` with ``score="paper"`` is the naive product of q.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap import _core
from crowdmap._validation import as_array
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap

SCORES = ("calibrated", "paper")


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
        ``"calibrated"`` (default) or ``"paper"`` (see the module docstring).
    floor
        Weight of the uniform component of the per-observation mixture, in [0, 1).
    gamma
        The paper's penalty per extra direction (used by ``"paper"``).
    empty
        Score s of a start in a cell without directions or off the map (1 would be
        neutral for ``"calibrated"``).
    """

    def __init__(
        self,
        flow_map: FlowMap,
        score: str = "calibrated",
        floor: float = 0.2,
        gamma: float = 0.5,
        empty: float = 0.0,
    ) -> None:
        if score not in SCORES:
            raise InputError(f"score: expected one of {', '.join(SCORES)}, got {score!r}")
        if not 0.0 <= floor < 1.0:
            raise InputError(f"floor: expected a weight in [0, 1), got {floor!r}")
        if not (np.isfinite(gamma) and gamma >= 0):
            raise InputError(f"gamma: expected a number >= 0, got {gamma!r}")
        self.flow_map = flow_map
        self.score = score
        self.floor = float(floor)
        self.gamma = float(gamma)
        self.empty = float(empty)
        if not (np.isfinite(self.empty) and self.empty >= 0):
            raise InputError(f"empty: expected a score >= 0, got {empty!r}")
        # The kernel's inputs, made once: the modes, and per cell the factor turning
        # pi - (angle to the nearest mode) into s (any finite value in empty cells).
        self._kernel_angles = np.ascontiguousarray(flow_map.mode_angle, dtype=np.float64)
        if score == "calibrated":
            norm = np.nan_to_num(expected_q_hat(flow_map.mode_angle), nan=1.0)
        else:
            n = np.sum(~np.isnan(flow_map.mode_angle), axis=-1)
            norm = 1.0 + (np.maximum(n, 1) - 1.0) * self.gamma
        self._kernel_scale = np.ascontiguousarray(1.0 / (np.pi * norm))

    def log_likelihood(self, poses: ArrayLike, observations: ArrayLike) -> NDArray[np.float64]:
        """Sum over observations of log p(observation | pose), for every pose.

        Parameters
        ----------
        poses
            Shape (P, 3): particle poses (x, y, theta), world frame.
        observations
            Shape (M, 4): [x, y, l, theta] in the robot frame.

        Returns
        -------
        ndarray, shape (P,)
            Finite log-likelihoods (0 for M = 0).
        """
        p = as_array(poses, "poses", ncols=3)
        obs = as_array(observations, "observations", ncols=4)
        if obs.shape[0] == 0:
            return np.zeros(p.shape[0])
        # One pass over particles x observations x modes in the Rust core: the numpy
        # version needed (P, M, K) temporaries and took 2.7 ms for 500 x 30 (the target is
        # 0.2 ms) and 0.85 s for 100,000 particles (benchmarks/localizer_update.py).
        grid = self.flow_map.grid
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
