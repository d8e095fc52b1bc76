"""Flow matching (the paper's q-hat and q), map quality, localization and navigation metrics.

For an observed direction theta and a cell with directions {phi_1 .. phi_n}:

- theta_m = min_i |wrap(theta - phi_i)|, the smallest angle to any of the cell's directions;
- q_hat = (pi - theta_m) / pi, in [0, 1];
- q = q_hat / (1 + (n - 1) * gamma), which stops a cell from scoring well by listing every
  direction (the paper's gamma = 0.5);
- a cell with no directions, or a point off the map, gives q_hat = q = 0.

q_hat rewards maps with many directions per cell, so report q and the number of directions
beside it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap, require_flow_map
from crowdmap.geometry import angle_difference


def direction_match(
    theta: NDArray[np.float64], directions: NDArray[np.float64], gamma: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """q_hat and q of directions against candidate direction sets.

    Parameters
    ----------
    theta
        Observed directions, shape (N,), rad.
    directions
        Shape (N, K), rad, NaN where absent.
    gamma
        Penalty per extra direction.

    Returns
    -------
    q_hat, q : ndarray, shape (N,)
    n : ndarray of int64, shape (N,)
        Number of directions each was matched against.
    """
    n = np.sum(~np.isnan(directions), axis=1)
    diff = angle_difference(theta[:, None], directions)
    diff[np.isnan(directions)] = np.inf
    theta_m = diff.min(axis=1, initial=np.inf)
    q_hat = np.where(n > 0, (np.pi - np.minimum(theta_m, np.pi)) / np.pi, 0.0)
    q = np.where(n > 0, q_hat / (1 + (np.maximum(n, 1) - 1) * gamma), 0.0)
    return q_hat, q, n.astype(np.int64)


def flow_match(
    flow_map: FlowMap, observations: ArrayLike, gamma: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Score each observation against the map cell it starts in.

    Parameters
    ----------
    flow_map
        The map.
    observations
        Shape (N, 4), [x, y, l, theta], world frame.
    gamma
        Penalty per extra direction (the paper's 0.5).

    Returns
    -------
    q_hat, q : ndarray, shape (N,)
        0 where the cell has no directions or the start is off the map.
    n : ndarray of int64, shape (N,)
        Directions in the observation's cell (0 off the map).
    """
    obs = as_array(observations, "observations", ncols=4)
    if not (np.isfinite(gamma) and gamma >= 0):
        raise InputError(f"gamma: expected a number >= 0, got {gamma!r}")
    angle, _ = flow_map.modes_at(obs[:, :2])
    return direction_match(obs[:, 3], angle, gamma)


@dataclass(frozen=True)
class HeldOutScore:
    """Scores of a map on observations it was not built from.

    Attributes
    ----------
    q_hat, q
        Mean over all observations (those in cells without directions count as 0).
    coverage
        Share of observations whose cell has at least one direction.
    n_observations
        Observations scored.
    mean_directions
        Mean number of directions over the map's cells that have any.
    n_slow
        Observations left out for being slower than ``min_speed``.
    nll
        Mean negative log density of the scored observations' (speed, direction) under
        the map (`FlowMap.log_density`, nats per (m/s rad)); movements in cells without
        modes get the map's fallback density, so every map is scored on every movement.
    nll_mapped
        The same over the observations in cells with modes (NaN if none).
    """

    q_hat: float
    q: float
    coverage: float
    n_observations: int
    mean_directions: float
    n_slow: int = 0
    nll: float = float("nan")
    nll_mapped: float = float("nan")

    def as_dict(self) -> dict[str, float | int]:
        """The scores as a plain dict (for JSON)."""
        return asdict(self)


class Density(Protocol):
    """A map that gives movements a (speed, direction) density: `FlowMap`, or
    `crowdmap.cliff.CliffMap`."""

    def log_density(
        self, xy: ArrayLike, speed: ArrayLike, angle: ArrayLike, concentration: float = 0.0
    ) -> NDArray[np.float64]:
        """Natural-log densities per (m/s rad), shape (N,), of movements starting at `xy`
        (N, 2) m with `speed` (N,) m/s and direction `angle` (N,) rad; `concentration`
        as in `FlowMap.log_density`."""
        ...


def held_out_score(
    flow_map: FlowMap,
    observations: ArrayLike,
    gamma: float = 0.5,
    min_speed: float = 0.0,
    dt: float = 1.0,
    density: Density | None = None,
    concentration: float = 0.0,
) -> HeldOutScore:
    """Mean q_hat, q, coverage and negative log-likelihood of `observations` against
    `flow_map` (see `flow_match` and `HeldOutScore`).

    Parameters
    ----------
    flow_map, observations, gamma
        As in `flow_match`.
    min_speed, dt
        Leave out (and count) observations slower than `min_speed` m/s, speed = l / dt;
        pass the mapper's own values to score what it maps (standing people have no
        direction).
    density
        The density that scores the NLL, if not `flow_map`'s own: a CLiFF-map's exact
        semi-wrapped normal mixture, whose directions `CliffMap.to_flow_map` gives as
        `flow_map`.
    concentration
        alpha >= 0 of the Dirichlet-process predictive density (`FlowMap.log_density`);
        0, the default, scores the mixture alone, as the maps-of-dynamics literature does.

    Raises
    ------
    InputError
        If there are no observations to score.
    """
    require_flow_map(flow_map)
    obs = as_array(observations, "observations", ncols=4)
    dt = positive(dt, "dt")
    if not (np.isfinite(min_speed) and min_speed >= 0):
        raise InputError(f"min_speed: expected a speed >= 0 m/s, got {min_speed!r}")
    slow = obs[:, 2] / dt < min_speed
    obs = obs[~slow]
    q_hat, q, n = flow_match(flow_map, obs, gamma)
    if q.size == 0:
        raise InputError("observations: nothing to score (no held-out observations)")
    dirs = flow_map.n_modes
    nll = -(flow_map if density is None else density).log_density(
        obs[:, :2], obs[:, 2] / dt, obs[:, 3], concentration
    )
    return HeldOutScore(
        q_hat=float(q_hat.mean()),
        q=float(q.mean()),
        coverage=float(np.mean(n > 0)),
        n_observations=int(q.size),
        mean_directions=float(dirs[dirs > 0].mean()) if np.any(dirs > 0) else 0.0,
        n_slow=int(slow.sum()),
        nll=float(nll.mean()),
        nll_mapped=float(nll[n > 0].mean()) if np.any(n > 0) else float("nan"),
    )


@dataclass(frozen=True)
class MapQuality:
    """How well a map reproduces a reference map.

    Attributes
    ----------
    q_hat
        Mean over the reference's cells with modes of the weighted q_hat of the reference
        directions against the map's (the paper's map quality), in [0, 1].
    q
        The same with the map's direction count penalised as in `flow_match`.
    coverage
        Share of those reference cells where the map has at least one direction.
    q_hat_covered, q_covered
        The same means over the covered cells only (accuracy where the map has anything
        to say); NaN when nothing is covered.
    loss
        1 - q_hat per cell on the reference's grid; NaN where the reference has no modes.
        A reference cell the map has no direction for has loss 1, as a totally wrong one.
    unmapped
        Reference grid shape: True where the reference has modes and the map none (the
        cells whose loss of 1 means "not mapped" rather than "wrong").
    """

    q_hat: float
    q: float
    coverage: float
    q_hat_covered: float
    q_covered: float
    loss: NDArray[np.float64]
    unmapped: NDArray[np.bool_]


def map_quality(flow_map: FlowMap, reference: FlowMap, gamma: float = 0.5) -> MapQuality:
    """Score `flow_map` against a reference map (for example a bird's-eye ground truth).

    Each reference cell with modes is looked up in `flow_map` at the cell's centre (so the
    two maps may have different grids). Its score is the weighted mean, over the reference
    modes (weights = reference mode weights), of q_hat (and q) of that mode's direction
    against the map's directions there; a cell the map has no direction for scores 0.
    """
    has = reference.n_modes > 0
    if not np.any(has):
        raise InputError("reference: the reference map has no cell with modes")
    centers = reference.grid.cell_centers()[has]
    map_angle, _ = flow_map.modes_at(centers)
    ref_angle = reference.mode_angle[has]
    ref_weight = np.nan_to_num(reference.mode_weight[has])
    q_hat_sum = np.zeros(ref_angle.shape[0])
    q_sum = np.zeros(ref_angle.shape[0])
    for j in range(ref_angle.shape[1]):
        present = ~np.isnan(ref_angle[:, j])
        q_hat, q, _ = direction_match(np.nan_to_num(ref_angle[:, j]), map_angle, gamma)
        q_hat_sum += np.where(present, q_hat, 0.0) * ref_weight[:, j]
        q_sum += np.where(present, q, 0.0) * ref_weight[:, j]
    total = np.sum(ref_weight, axis=1)
    cell_q_hat, cell_q = q_hat_sum / total, q_sum / total
    covered = np.any(~np.isnan(map_angle), axis=1)
    loss = np.full(reference.grid.shape, np.nan)
    loss[has] = 1.0 - cell_q_hat
    unmapped = np.zeros(reference.grid.shape, dtype=bool)
    unmapped[has] = ~covered
    return MapQuality(
        q_hat=float(cell_q_hat.mean()),
        q=float(cell_q.mean()),
        coverage=float(covered.mean()),
        q_hat_covered=float(cell_q_hat[covered].mean()) if covered.any() else float("nan"),
        q_covered=float(cell_q[covered].mean()) if covered.any() else float("nan"),
        loss=loss,
        unmapped=unmapped,
    )


def position_errors(estimate: ArrayLike, truth: ArrayLike) -> NDArray[np.float64]:
    """Distance between estimated and true positions at each step, shape (T,), metres.

    Parameters
    ----------
    estimate, truth
        Poses (x, y, theta), shape (T, 3), world frame.
    """
    est = as_array(estimate, "estimate", ncols=3)
    tru = as_array(truth, "truth", ncols=3)
    if est.shape != tru.shape:
        raise InputError(f"estimate, truth: expected equal shapes, got {est.shape}, {tru.shape}")
    return np.hypot(est[:, 0] - tru[:, 0], est[:, 1] - tru[:, 1])


def trajectory_errors(estimate: ArrayLike, truth: ArrayLike) -> dict[str, float]:
    """Localization error of a trajectory (the paper's Table 1 metric and companions).

    Returns
    -------
    dict
        ``mse`` (m², mean over steps of the squared position error), ``rmse`` (m),
        ``final_error`` (m), ``heading_error`` (rad, mean absolute) and ``share_above_1m``
        (share of steps with a position error above 1 m).
    """
    d = position_errors(estimate, truth)
    if d.size == 0:
        raise InputError("estimate, truth: expected at least one pose (x, y, theta) each")
    heading = angle_difference(np.asarray(estimate)[:, 2], np.asarray(truth)[:, 2])
    return {
        "mse": float(np.mean(d**2)),
        "rmse": float(np.sqrt(np.mean(d**2))),
        "final_error": float(d[-1]),
        "heading_error": float(np.mean(heading)),
        "share_above_1m": float(np.mean(d > 1.0)),
    }


def ca_actions(
    velocity: ArrayLike,
    dt: float,
    t_traj: float = 0.5,
    threshold: float = 0.15,
    release: float | None = None,
    min_duration: float = 0.0,
) -> int:
    """The paper's number of collision-avoidance (CA) actions of one trajectory.

    With w = round(t_traj / dt) steps, the robot's acceleration at step t >= w is
    a_t = |v_t - v_(t-w)| / (w dt), the change of its velocity *vector* (so turning counts
    as well as braking) over the last t_traj seconds. An action is a maximal run of
    consecutive steps with a_t > threshold: the count is the number of such runs (a
    manoeuvre that lasts several steps is one action). That is the paper's detector,
    the default. `release` and `min_duration` make a detector that does not count an
    acceleration hovering at the threshold as many actions: an action starts when a_t
    exceeds `threshold` and lasts while a_t stays above `release` (hysteresis), and counts
    only if it lasts at least `min_duration`.

    Parameters
    ----------
    velocity : (T, 2)
        The robot's velocity at each step, world frame, m/s.
    dt
        Step, s.
    t_traj
        Window, s (the paper's 0.5).
    threshold
        Acceleration threshold, m/s² (the paper's 0.15).
    release
        Acceleration below which an action ends, m/s², at most `threshold`; None (the
        paper): `threshold`.
    min_duration
        Shortest action counted, s (the paper: 0, every run of steps).
    """
    v = as_array(velocity, "velocity", ncols=2)
    if not (dt > 0 and t_traj > 0 and threshold >= 0):
        raise InputError(
            f"dt, t_traj, threshold: expected > 0, > 0, >= 0, got {dt}, {t_traj}, {threshold}"
        )
    low = threshold if release is None else release
    if not (0 <= low <= threshold and min_duration >= 0):
        raise InputError(
            f"release, min_duration: expected 0 <= release <= threshold ({threshold}) and "
            f"min_duration >= 0 s, got {release}, {min_duration}"
        )
    w = max(1, round(t_traj / dt))
    if len(v) <= w:
        return 0
    accel = np.linalg.norm(v[w:] - v[:-w], axis=1) / (w * dt)
    # steps an action must last (a hair below, so that 5 x 0.1 s makes 0.5 s)
    min_steps = math.ceil(min_duration / dt - 1e-9)
    count, start = 0, None
    for t, a in enumerate(accel):
        if start is None and a > threshold:
            start = t
        elif start is not None and not a > low:
            count += t - start >= min_steps
            start = None
    if start is not None:
        count += len(accel) - start >= min_steps
    return count


def proximity(
    robot_xy: ArrayLike,
    people_xy: list[NDArray[np.float64]],
    dt: float,
    intimate: float = 0.45,
    personal: float = 1.2,
) -> dict[str, float]:
    """How close the robot came to people, by centre-to-centre distance.

    Parameters
    ----------
    robot_xy : (T, 2)
        The robot's position at each step, m.
    people_xy
        T arrays (N_t, 2): everyone's position at each step, m.
    dt
        Step, s.
    intimate, personal
        Hall's proxemic zone radii, m.

    Returns
    -------
    dict
        ``min_distance`` (m; inf with nobody around), ``time_intimate`` and
        ``time_personal`` (s with someone closer than each radius).
    """
    r = as_array(robot_xy, "robot_xy", ncols=2)
    if len(people_xy) != len(r):
        raise InputError(f"people_xy: expected one array per step ({len(r)}), got {len(people_xy)}")
    nearest = np.array(
        [
            np.min(np.linalg.norm(p - x, axis=1)) if len(p) else np.inf
            for x, p in zip(r, people_xy, strict=True)
        ]
    )
    return {
        "min_distance": float(nearest.min()) if len(nearest) else float("inf"),
        "time_intimate": float(np.count_nonzero(nearest < intimate) * dt),
        "time_personal": float(np.count_nonzero(nearest < personal) * dt),
    }
