"""FlowMap: a grid whose cells hold the crowd's main flow directions.

Each cell holds up to K modes, sorted by decreasing weight. A mode is a direction (rad,
(-pi, pi]), a mean speed (m/s), a weight (its share of the cell's clustered observations;
a cell's weights sum to 1), a count (observations clustered into it, out of the cell's
bounded sample: at most the mapper's ``max_samples_per_cell``), a direction spread (von
Mises concentration kappa, 1/rad^2 roughly: circular std ~ 1/sqrt(kappa) for large kappa)
and a speed spread (std of the speed, m/s). Absent modes are NaN (angle, speed, weight,
kappa, speed std) and 0 (count). `cell_count` is every observation that started in the
cell, including those too slow to cluster and cells too sparse to get modes. `coverage` is
how long each cell was watched (in the robot's sensor range, or in a recording's field of
view), seconds; NaN means unknown.

`log_density` turns a cell's modes into a density of (speed, direction): the mixture
sum_k w_k VonMises(direction; angle_k, kappa_k) TruncNormal(speed; speed_k, speed_std_k)
with the normal truncated to speeds >= 0; cells without modes and points off the grid get
the fallback: uniform direction times the map-wide speed distribution (`reference_speed`).

File format (``.npz``, version 2), readable with numpy alone (``np.load(path)``):

==================  ===================  ==============================================
array               shape, dtype         meaning
==================  ===================  ==============================================
``format_version``  (), int64            2 (1: files without the last three arrays)
``origin``          (2,), float64        world (x, y) of cell (0, 0)'s lower-left corner, m
``resolution``      (), float64          cell side, m
``shape``           (2,), int64          (rows, cols)
``mode_angle``      (rows, cols, K)      direction, rad, NaN where absent
``mode_speed``      (rows, cols, K)      mean speed, m/s, NaN where absent
``mode_weight``     (rows, cols, K)      weight, NaN where absent
``mode_count``      (rows, cols, K)      sampled observations in the mode (int64), 0 if absent
``cell_count``      (rows, cols), int64  observations in the cell
``mode_kappa``      (rows, cols, K)      von Mises concentration of the direction, >= 0,
                                         NaN where absent (version 2)
``mode_speed_std``  (rows, cols, K)      std of the speed, m/s, > 0, NaN where absent
                                         (version 2)
``coverage``        (rows, cols)         seconds watched, >= 0; NaN = unknown (version 2)
``meta``            (), str              JSON: parameters used, data sources
==================  ===================  ==============================================

Version-1 files still load: every present mode gets ``DEFAULT_KAPPA`` (the concentration
of a direction spread with circular standard deviation ``DEFAULT_DIRECTION_STD`` = 0.5
rad) and ``DEFAULT_SPEED_STD`` (0.3 m/s), and coverage is NaN everywhere (unknown: the flow
measurement model then treats cells with ``cell_count > 0`` as watched equally long and
the others as never watched, see `crowdmap.localization.flow_model`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import i0e, log_ndtr

from crowdmap._files import atomic_write, npz_path, read_npz, saved_npz
from crowdmap._validation import as_array
from crowdmap.errors import InputError, file_error
from crowdmap.grid import Grid

#: Version written by `FlowMap.save`; `FlowMap.load` reads 1 and 2.
FORMAT_VERSION = 2

#: Circular standard deviation of a mode's direction assumed where a map has no spread
#: (format-1 files, maps built without one), rad.
DEFAULT_DIRECTION_STD = 0.5
#: Speed standard deviation assumed likewise, m/s.
DEFAULT_SPEED_STD = 0.3
#: Largest concentration stored (circular std about 0.1 rad, 5.7 degrees): identical
#: directions would otherwise give an infinite kappa. (A mode of one direction has no
#: measured spread and gets `DEFAULT_KAPPA` from the mapper instead.)
KAPPA_MAX = 100.0
#: Smallest speed std stored, m/s (a mode of identical speeds would give 0).
SPEED_STD_MIN = 0.05
#: Map-wide speed distribution of a map without any mode (mean, std), m/s: a typical
#: walking speed.
FALLBACK_SPEED = (1.2, 0.5)
#: Largest map crowdmap builds (`CrowdMapper.flow_map`, `CliffMap.to_flow_map`), bytes of
#: its arrays: bounds the memory.
MAX_MAP_BYTES = 2e9
#: How far above 1 a cell's mode weights may sum (rounding in files written elsewhere).
_WEIGHT_SUM_TOL = 1e-6

_ARRAYS_V1 = (
    "format_version",
    "origin",
    "resolution",
    "shape",
    "mode_angle",
    "mode_speed",
    "mode_weight",
    "mode_count",
    "cell_count",
    "meta",
)
_ARRAYS = (*_ARRAYS_V1, "mode_kappa", "mode_speed_std", "coverage")


def kappa_from_resultant(r_bar: ArrayLike, n: ArrayLike | None = None) -> NDArray[np.float64]:
    """Von Mises concentration from a mean resultant length (maximum likelihood, A1^-1).

    Best and Fisher's (1981) piecewise approximation of the inverse of
    A1(kappa) = I1(kappa) / I0(kappa) (also in Mardia and Jupp, section 5.3), then, for
    samples of fewer than 15, their small-sample bias correction; capped at `KAPPA_MAX`.

    Parameters
    ----------
    r_bar
        Mean resultant length in [0, 1] (values outside are clipped), any shape.
    n
        Sample sizes (same shape), or None for no small-sample correction.

    Returns
    -------
    ndarray
        kappa in [0, KAPPA_MAX], the shape of `r_bar`.
    """
    r = np.clip(np.asarray(r_bar, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(
            r < 0.53,
            2 * r + r**3 + 5 * r**5 / 6,
            np.where(r < 0.85, -0.4 + 1.39 * r + 0.43 / (1 - r), 1 / (r**3 - 4 * r**2 + 3 * r)),
        )
        if n is not None:
            m = np.asarray(n, dtype=np.float64)
            small = np.where(
                kappa < 2,
                np.maximum(kappa - 2 / (m * kappa), 0.0),
                (m - 1) ** 3 * kappa / (m**3 + m),
            )
            kappa = np.where(m < 15, small, kappa)
    out: NDArray[np.float64] = np.clip(
        np.nan_to_num(kappa, nan=KAPPA_MAX, posinf=KAPPA_MAX), 0.0, KAPPA_MAX
    )
    return out


#: `DEFAULT_DIRECTION_STD` as a concentration: wrapped-normal std sigma has mean resultant
#: length exp(-sigma^2 / 2).
DEFAULT_KAPPA = float(kappa_from_resultant(np.exp(-(DEFAULT_DIRECTION_STD**2) / 2)))


def movement_arrays(
    xy: ArrayLike, speed: ArrayLike, angle: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Movements to score as (N, 2) start positions, (N,) speeds and (N,) directions,
    or an `InputError` naming the arguments that do not fit."""
    p = as_array(xy, "xy", ncols=2)
    v = as_array(speed, "speed").reshape(-1)
    a = as_array(angle, "angle").reshape(-1)
    if v.shape[0] != p.shape[0] or a.shape[0] != p.shape[0]:
        raise InputError(
            f"xy, speed, angle: expected (N, 2), (N,) and (N,), got {p.shape}, "
            f"{v.shape} and {a.shape}"
        )
    return p, v, a


def truncated_normal_logpdf(x: ArrayLike, mean: ArrayLike, std: ArrayLike) -> NDArray[np.float64]:
    """Log density of a normal truncated to [0, inf), at `x` >= 0 (-inf below 0).

    Parameters
    ----------
    x, mean, std
        Broadcastable arrays (m/s for speeds); `std` > 0.
    """
    x, mean, std = (np.asarray(a, dtype=np.float64) for a in (x, mean, std))
    z = (x - mean) / std
    out = -0.5 * z**2 - np.log(std) - 0.5 * np.log(2 * np.pi) - log_ndtr(mean / std)
    return np.where(x >= 0, out, -np.inf)


def von_mises_logpdf(angle: ArrayLike, mu: ArrayLike, kappa: ArrayLike) -> NDArray[np.float64]:
    """Log density of a von Mises distribution, per rad (broadcastable arrays)."""
    angle, mu, kappa = (np.asarray(a, dtype=np.float64) for a in (angle, mu, kappa))
    # log I0(kappa) = log(i0e(kappa)) + kappa, without overflow
    out: NDArray[np.float64] = kappa * (np.cos(angle - mu) - 1) - np.log(2 * np.pi * i0e(kappa))
    return out


def check_concentration(value: float) -> float:
    """`value` as a Dirichlet-process concentration alpha (a finite number >= 0).

    Raises
    ------
    InputError
        Naming ``concentration``, otherwise.
    """
    alpha = float(value)
    if not (np.isfinite(alpha) and alpha >= 0):
        raise InputError(f"concentration: expected a number >= 0, got {value!r}")
    return alpha


def dirichlet_predictive(
    log_mixture: NDArray[np.float64],
    log_reference: NDArray[np.float64],
    n: ArrayLike,
    concentration: float,
) -> NDArray[np.float64]:
    """log((n p_c + alpha p_ref) / (n + alpha)): a Dirichlet-process mixture's predictive
    density given n movements (Blackwell and MacQueen 1973; Neal 2000, eq. 3.7).

    Parameters
    ----------
    log_mixture, log_reference
        Shape (N,): log p_c (the cell's fitted mixture) and log p_ref (the fallback), per
        (m/s rad).
    n
        Shape (N,) or a scalar: the movements behind the mixture, >= 0.
    concentration
        alpha >= 0, in movements (as `check_concentration` returns it); 0 returns
        `log_mixture` unchanged.
    """
    if concentration == 0:
        return log_mixture
    m = np.asarray(n, dtype=np.float64)
    with np.errstate(divide="ignore"):  # n = 0: the fallback alone
        out: NDArray[np.float64] = np.logaddexp(
            np.log(m) + log_mixture, np.log(concentration) + log_reference
        ) - np.log(m + concentration)
    return out


def _filled(values: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """`FlowMap.mode_kappa`, `mode_speed_std` or `coverage` of a constructed map, which
    ``__post_init__`` has filled in where the caller gave None."""
    return cast("NDArray[np.float64]", values)


# ROS map_server trinary values: 254 free, 0 occupied, 205 unknown.
_PGM_FREE, _PGM_UNKNOWN = 254, 205


def require_flow_map(value: object, name: str = "flow_map") -> FlowMap:
    """`value` if it is a `FlowMap`, else an `InputError` naming `name` (a path, say,
    which `FlowMap.load` reads)."""
    if not isinstance(value, FlowMap):
        hint = " (FlowMap.load reads a file)" if isinstance(value, str | PathLike) else ""
        raise InputError(f"{name}: expected a FlowMap, got {type(value).__name__}{hint}")
    return value


@dataclass(frozen=True, eq=False)  # maps compare by identity: arrays have no one truth value
class FlowMap:
    """A crowd-flow map. See the module docstring for the meaning of each array.

    Parameters
    ----------
    grid
        The cells.
    mode_angle, mode_speed, mode_weight
        Shape (rows, cols, K), float64, NaN where a mode is absent.
    mode_count
        Shape (rows, cols, K), int64.
    cell_count
        Shape (rows, cols), int64.
    meta
        JSON-serialisable metadata (parameters, data sources, counts).
    mode_kappa
        Shape (rows, cols, K), von Mises concentration >= 0 of each present mode; None
        gives every present mode `DEFAULT_KAPPA`. Set to NaN where a mode is absent.
    mode_speed_std
        Shape (rows, cols, K), speed std > 0, m/s; None gives `DEFAULT_SPEED_STD`.
        Set to NaN where a mode is absent.
    coverage
        Shape (rows, cols), seconds each cell was watched, >= 0 or NaN (unknown); None
        is unknown everywhere.
    """

    grid: Grid
    mode_angle: NDArray[np.float64]
    mode_speed: NDArray[np.float64]
    mode_weight: NDArray[np.float64]
    mode_count: NDArray[np.int64]
    cell_count: NDArray[np.int64]
    meta: dict[str, Any] = field(default_factory=dict)
    mode_kappa: NDArray[np.float64] | None = None
    mode_speed_std: NDArray[np.float64] | None = None
    coverage: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        rows, cols = self.grid.shape
        angle = np.asarray(self.mode_angle, dtype=np.float64)
        if angle.ndim != 3 or angle.shape[:2] != (rows, cols):
            raise InputError(f"mode_angle: expected shape ({rows}, {cols}, K), got {angle.shape}")
        present = ~np.isnan(angle)
        if self.mode_kappa is None:
            object.__setattr__(self, "mode_kappa", np.where(present, DEFAULT_KAPPA, np.nan))
        if self.mode_speed_std is None:
            object.__setattr__(self, "mode_speed_std", np.where(present, DEFAULT_SPEED_STD, np.nan))
        if self.coverage is None:
            object.__setattr__(self, "coverage", np.full((rows, cols), np.nan))
        for name in ("mode_speed", "mode_weight", "mode_count", "mode_kappa", "mode_speed_std"):
            if np.shape(getattr(self, name)) != angle.shape:
                raise InputError(
                    f"{name}: expected shape {angle.shape}, got {np.shape(getattr(self, name))}"
                )
        for name in ("cell_count", "coverage"):
            if np.shape(getattr(self, name)) != (rows, cols):
                raise InputError(
                    f"{name}: expected shape ({rows}, {cols}), got {np.shape(getattr(self, name))}"
                )
        if np.any(present & ((angle <= -np.pi) | (angle > np.pi))):
            raise InputError("mode_angle: expected radians in (-pi, pi]")
        kappa = np.where(present, np.asarray(self.mode_kappa, dtype=np.float64), np.nan)
        if not np.all((kappa[present] >= 0) & np.isfinite(kappa[present])):
            raise InputError("mode_kappa: expected a finite concentration >= 0 for every mode")
        speed_std = np.where(present, np.asarray(self.mode_speed_std, dtype=np.float64), np.nan)
        if not np.all((speed_std[present] > 0) & np.isfinite(speed_std[present])):
            raise InputError("mode_speed_std: expected a finite std > 0 m/s for every mode")
        coverage = np.asarray(self.coverage, dtype=np.float64)
        if np.any(coverage < 0) or np.any(np.isinf(coverage)):
            raise InputError("coverage: expected seconds >= 0 (NaN for unknown)")
        speed = np.asarray(self.mode_speed, dtype=np.float64)
        if np.any(present & ((speed < 0) | np.isinf(speed))):
            raise InputError("mode_speed: expected m/s >= 0 (NaN for a mode without one)")
        weight = np.asarray(self.mode_weight, dtype=np.float64)
        if not np.all((weight[present] >= 0) & (weight[present] <= 1)):
            raise InputError("mode_weight: expected a weight in [0, 1] for every mode")
        if np.any(np.sum(np.where(present, weight, 0.0), axis=-1) > 1 + _WEIGHT_SUM_TOL):
            raise InputError("mode_weight: expected each cell's weights to sum to at most 1")
        for name in ("mode_count", "cell_count"):
            value = np.asarray(getattr(self, name))
            if value.dtype.kind not in "iub" and np.any(value != np.floor(value)):
                raise InputError(f"{name}: expected whole counts, got {value.dtype} fractions")
            if np.any(value < 0):
                raise InputError(f"{name}: expected counts >= 0")
        object.__setattr__(self, "mode_angle", angle)
        object.__setattr__(self, "mode_speed", speed)
        object.__setattr__(self, "mode_weight", weight)
        object.__setattr__(self, "mode_count", np.asarray(self.mode_count, dtype=np.int64))
        object.__setattr__(self, "cell_count", np.asarray(self.cell_count, dtype=np.int64))
        object.__setattr__(self, "mode_kappa", kappa)
        object.__setattr__(self, "mode_speed_std", speed_std)
        object.__setattr__(self, "coverage", coverage)
        try:  # fail now, not at save time (which sorts the keys too)
            json.dumps(self.meta, sort_keys=True)
        except (TypeError, ValueError) as err:
            raise InputError(f"meta: expected a JSON object with string keys: {err}") from None

    @classmethod
    def _trusted(
        cls,
        grid: Grid,
        mode_angle: NDArray[np.float64],
        mode_speed: NDArray[np.float64],
        mode_weight: NDArray[np.float64],
        mode_count: NDArray[np.int64],
        cell_count: NDArray[np.int64],
        meta: dict[str, Any],
        mode_kappa: NDArray[np.float64],
        mode_speed_std: NDArray[np.float64],
        coverage: NDArray[np.float64],
    ) -> FlowMap:
        """A map from arrays its producer guarantees to be what the constructor would make
        of them (the dtypes and shapes above, mode angles in (-pi, pi], NaN in every float
        layer exactly where a mode is absent, valid spreads and coverage, JSON-safe meta),
        without the constructor's checks: on a large map they cost more than a small
        update of it (`crowdmap.mapper.CrowdMapper.flow_map`)."""
        out = object.__new__(cls)
        values: dict[str, Any] = {
            "grid": grid,
            "mode_angle": mode_angle,
            "mode_speed": mode_speed,
            "mode_weight": mode_weight,
            "mode_count": mode_count,
            "cell_count": cell_count,
            "meta": meta,
            "mode_kappa": mode_kappa,
            "mode_speed_std": mode_speed_std,
            "coverage": coverage,
        }
        for name, value in values.items():
            object.__setattr__(out, name, value)
        return out

    @property
    def max_modes(self) -> int:
        """K, the number of mode slots per cell."""
        return int(self.mode_angle.shape[2])

    @property
    def n_modes(self) -> NDArray[np.int64]:
        """Number of modes per cell, shape (rows, cols)."""
        n: NDArray[np.int64] = np.sum(~np.isnan(self.mode_angle), axis=2).astype(np.int64)
        return n

    @property
    def watched(self) -> NDArray[np.bool_]:
        """Cells someone watched, shape (rows, cols): coverage > 0 or people counted
        there (where coverage is unknown, NaN, people counted)."""
        seen: NDArray[np.bool_] = (self.cell_count > 0) | (
            np.nan_to_num(_filled(self.coverage)) > 0
        )
        return seen

    def modes_at(self, xy: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mode directions and weights of the cells containing world points.

        Parameters
        ----------
        xy
            Points, shape (N, 2), metres.

        Returns
        -------
        angle, weight : ndarray, shape (N, K)
            NaN where the cell has fewer modes or the point is off the grid.
        """
        rows, cols, inside = self.grid.cell_of(xy)
        angle = self.mode_angle[rows, cols]
        weight = self.mode_weight[rows, cols]
        angle[~inside] = np.nan
        weight[~inside] = np.nan
        return angle, weight

    # --------------------------------------------------------------- density

    def reference_speed(self) -> tuple[float, float]:
        """The map-wide speed distribution (mean, std), m/s, of the fallback density.

        The moments of all modes pooled, each weighted by its `mode_count` (by its weight
        where no mode has a count): mean = sum n_k s_k / sum n_k and
        var = sum n_k (sigma_k^2 + (s_k - mean)^2) / sum n_k. Modes without a speed
        (baseline maps) are left out; `FALLBACK_SPEED` if none is left.
        """
        speed, std = self.mode_speed, _filled(self.mode_speed_std)
        ok = ~np.isnan(self.mode_angle) & np.isfinite(speed) & (speed >= 0)
        n = self.mode_count.astype(np.float64)
        if np.sum(n[ok]) <= 0:
            n = np.nan_to_num(self.mode_weight)
        w, s, sd = n[ok], speed[ok], std[ok]
        if w.size == 0 or np.sum(w) <= 0:
            return FALLBACK_SPEED
        mean = float(np.sum(w * s) / np.sum(w))
        var = float(np.sum(w * (sd**2 + (s - mean) ** 2)) / np.sum(w))
        return mean, max(float(np.sqrt(var)), SPEED_STD_MIN)

    def reference_log_density(self, speed: ArrayLike) -> NDArray[np.float64]:
        """Log of the fallback density: uniform direction x `reference_speed`.

        Parameters
        ----------
        speed
            Shape (N,), m/s.

        Returns
        -------
        ndarray, shape (N,)
            Natural log, per (m/s rad); -inf for negative speeds.
        """
        mean, std = self.reference_speed()
        out: NDArray[np.float64] = truncated_normal_logpdf(speed, mean, std) - np.log(2 * np.pi)
        return out

    def log_density(
        self, xy: ArrayLike, speed: ArrayLike, angle: ArrayLike, concentration: float = 0.0
    ) -> NDArray[np.float64]:
        """Log density of movements' (speed, direction) given the cell they start in.

        In a cell with modes: log sum_k w_k VonMises(angle; mode_angle_k, mode_kappa_k)
        TruncNormal(speed; mode_speed_k, mode_speed_std_k), the normal truncated to speeds
        >= 0 (so it integrates to 1 over speed in [0, inf) and angle over a turn). Cells
        without modes (or whose modes have no speed, as baseline maps) and points off the
        grid get `reference_log_density`.

        With ``concentration`` alpha > 0, a cell's density is the predictive density of a
        Dirichlet-process mixture given its clustered movements (Blackwell and MacQueen
        1973; Neal 2000, eq. 3.7): (n p_c + alpha p_ref) / (n + alpha), n the movements
        behind the cell's modes (their `mode_count`; a smoothed cell's are its
        neighbour's), p_c the mixture above and p_ref the fallback. The next movement
        then belongs to a flow the cell has not shown with probability alpha / (n + alpha),
        so one walking against a tight flow costs at most -log(alpha p_ref / (n + alpha))
        instead of hundreds of nats. 0 (the default) is the mixture alone, as the
        maps-of-dynamics literature scores it.

        Parameters
        ----------
        xy
            Start positions, shape (N, 2), m, world frame.
        speed
            Shape (N,), m/s (distance walked in 1 s).
        angle
            Directions, shape (N,), rad, world frame.
        concentration
            alpha >= 0, in movements.

        Returns
        -------
        ndarray, shape (N,)
            Natural log of a density per (m/s rad); -inf only for negative speeds.
        """
        alpha = check_concentration(concentration)
        p, v, a = movement_arrays(xy, speed, angle)
        out = self.reference_log_density(v)
        rows, cols, inside = self.grid.cell_of(p)
        w = self.mode_weight[rows, cols]
        usable = np.isfinite(self.mode_speed[rows, cols]) & (w > 0)
        has = inside & np.any(usable, axis=1)
        if not np.any(has):
            return out
        r, c = rows[has], cols[has]
        with np.errstate(divide="ignore"):
            terms = (
                np.log(np.where(usable[has], w[has], 0.0))
                + von_mises_logpdf(
                    a[has, None], self.mode_angle[r, c], _filled(self.mode_kappa)[r, c]
                )
                + truncated_normal_logpdf(
                    v[has, None], self.mode_speed[r, c], _filled(self.mode_speed_std)[r, c]
                )
            )
        terms = np.where(usable[has], terms, -np.inf)
        top = np.max(terms, axis=1, keepdims=True)
        safe = np.where(np.isfinite(top), top, 0.0)
        with np.errstate(divide="ignore"):
            mixture = (safe + np.log(np.sum(np.exp(terms - safe), axis=1, keepdims=True)))[:, 0]
        if alpha > 0:
            n = np.sum(np.where(usable[has], self.mode_count[r, c], 0), axis=1)
            mixture = dirichlet_predictive(mixture, out[has], n, alpha)
        out[has] = mixture
        return out

    # ------------------------------------------------------------------ files

    def save(self, path: str | PathLike[str]) -> Path:
        """Write the map as a version-2 ``.npz`` atomically (temp file, then rename).

        Returns
        -------
        Path
            The path written (``.npz`` is appended if missing, as numpy does).
        """
        p = Path(path)
        if p.is_dir():
            raise file_error(p, None, "is a folder; expected a file name for the flow map")
        p = npz_path(p)
        arrays: dict[str, ArrayLike] = {
            "format_version": np.int64(FORMAT_VERSION),
            "origin": np.asarray(self.grid.origin, dtype=np.float64),
            "resolution": np.float64(self.grid.resolution),
            "shape": np.asarray(self.grid.shape, dtype=np.int64),
            "mode_angle": self.mode_angle,
            "mode_speed": self.mode_speed,
            "mode_weight": self.mode_weight,
            "mode_count": self.mode_count,
            "cell_count": self.cell_count,
            "mode_kappa": _filled(self.mode_kappa),
            "mode_speed_std": _filled(self.mode_speed_std),
            "coverage": _filled(self.coverage),
            "meta": np.str_(json.dumps(self.meta, sort_keys=True)),
        }
        atomic_write(p, lambda f: np.savez_compressed(f, allow_pickle=False, **arrays))
        return p

    @classmethod
    def load(cls, path: str | PathLike[str]) -> FlowMap:
        """Read a map written by `save` (format 2) or by crowdmap before it (format 1).

        Format-1 maps get the defaults of the module docstring (spreads from
        `DEFAULT_DIRECTION_STD` and `DEFAULT_SPEED_STD`, coverage unknown). Never unpickles.
        A `path` that does not exist but whose ``.npz`` does is read as that file, the one
        `save` writes for it.

        Raises
        ------
        InputError
            Naming the file, for a missing, truncated, corrupted or non-npz file, another
            format version, a missing array or inconsistent shapes.
        """
        p = saved_npz(Path(path))
        try:
            data = read_npz(p, {1: _ARRAYS_V1, 2: _ARRAYS}, FORMAT_VERSION, "crowdmap flow map")
            grid = Grid(tuple(data["origin"]), float(data["resolution"]), tuple(data["shape"]))
            return cls(
                grid,
                data["mode_angle"],
                data["mode_speed"],
                data["mode_weight"],
                data["mode_count"],
                data["cell_count"],
                json.loads(str(data["meta"])),
                data.get("mode_kappa"),
                data.get("mode_speed_std"),
                data.get("coverage"),
            )
        except InputError as exc:
            message = str(exc)
            if message.startswith(str(p)):
                raise
            raise file_error(p, None, f"inconsistent flow map: {message}") from None
        except (ValueError, TypeError, KeyError) as exc:
            raise file_error(p, None, f"inconsistent flow map: {exc}") from None

    def to_ros_map(self, path: str | PathLike[str]) -> tuple[Path, Path]:
        """Export traversability for ROS ``map_server``: a PGM image and its YAML.

        Cells where pedestrians were observed (``cell_count > 0``) are free (254), all
        others unknown (205); nothing is marked occupied, since walking people say where
        one can go, not where walls are. The image's top row is the grid's last (northern)
        row, as map_server expects.

        Parameters
        ----------
        path
            The ``.pgm`` path; the ``.yaml`` is written beside it with the same stem.

        Returns
        -------
        (Path, Path)
            The PGM and YAML paths.
        """
        pgm = Path(path).with_suffix(".pgm")
        yaml = pgm.with_suffix(".yaml")
        rows, cols = self.grid.shape
        img = np.where(self.cell_count > 0, _PGM_FREE, _PGM_UNKNOWN).astype(np.uint8)[::-1]
        header = f"P5\n# crowdmap traversability\n{cols} {rows}\n255\n".encode("ascii")
        atomic_write(pgm, lambda f: f.write(header + img.tobytes()))
        x0, y0 = self.grid.origin
        text = (
            f"image: {pgm.name}\n"
            f"mode: trinary\n"
            f"resolution: {self.grid.resolution!r}\n"
            f"origin: [{x0!r}, {y0!r}, 0.0]\n"
            f"negate: 0\n"
            f"occupied_thresh: 0.65\n"
            f"free_thresh: 0.196\n"
        )
        atomic_write(yaml, lambda f: f.write(text.encode("utf-8")))
        return pgm, yaml
