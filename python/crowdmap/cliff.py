"""CLiFF-maps (Kucner et al. 2017; online CLiFF-map, Zhu et al. 2025): read, score, write.

A CLiFF-map CSV has one row per mixture component, no header::

    x  y  mean_speed  mean_angle  cov_ss  cov_sa  cov_as  cov_aa  weight  motion_ratio

(x, y) is the centre of the component's cell (1 m cells centred on integer coordinates in
the published ATC maps); a cell has one or more rows, whose weights sum to 1. Each
component is a semi-wrapped normal over (speed, angle): a 2-D normal with mean (mean_speed,
mean_angle) and covariance [[cov_ss, cov_sa], [cov_as, cov_aa]], summed over the angle
shifted by -2 pi, 0 and +2 pi. Here the observed angle's difference to the component's
mean is first wrapped to (-pi, pi], so the density does not depend on the 2 pi range
either angle is given in. motion_ratio is the cell's amount of observed motion.

`CliffMap.log_density` is that density, per (m/s rad), the same unit as
`crowdmap.flowmap.FlowMap.log_density`, so the two kinds of map score held-out movements
on one scale. Outside the mapped cells both fall back to a uniform direction times the
map-wide speed distribution (a normal truncated at 0 with the components' pooled moments).
`write_cliff` writes a crowdmap `FlowMap` in this format: each mode becomes a component
with its speed and direction, a covariance diag(speed_std², 1 / kappa) (the von Mises
spread as the normal's variance, the usual large-kappa approximation) and the cell's
observation count as motion_ratio. Directions, weights and so q̂ and q survive the round
trip exactly; the density does not: a wrapped normal falls off faster than the von Mises in
its tails, so a movement far from every mode scores much lower when read back (the README
gives the held-out NLL of a map before and after the round trip).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from crowdmap._files import atomic_write
from crowdmap._validation import as_array
from crowdmap.datasets._table import read_table
from crowdmap.errors import InputError, file_error
from crowdmap.flowmap import (
    MAX_MAP_BYTES,
    SPEED_STD_MIN,
    FlowMap,
    _filled,
    check_concentration,
    dirichlet_predictive,
    movement_arrays,
    truncated_normal_logpdf,
)
from crowdmap.geometry import wrap_angle

#: Smallest eigenvalue a component's covariance is given when read, (m/s)² or rad².
EIGEN_FLOOR = 1e-6
COLUMNS = "x y mean_speed mean_angle cov_ss cov_sa cov_as cov_aa weight motion_ratio"


@dataclass(frozen=True)
class CliffMap:
    """A CLiFF-map: components of semi-wrapped normals in square cells.

    Attributes
    ----------
    center : (N, 2)
        Each component's cell centre, m.
    mean : (N, 2)
        Mean (speed m/s, angle rad).
    covariance : (N, 2, 2)
        Covariance of (speed, angle), symmetric positive definite.
    weight : (N,)
        Mixing weight within the cell.
    motion_ratio : (N,)
        The cell's amount of observed motion.
    resolution
        Cell side, m.
    n_repaired
        Components whose covariance was not positive definite as read and had its
        eigenvalues raised to `EIGEN_FLOOR`.
    n_renormalised
        Cells whose weights, as read, did not sum to 1 (within 1e-3) and were rescaled.
    """

    center: NDArray[np.float64]
    mean: NDArray[np.float64]
    covariance: NDArray[np.float64]
    weight: NDArray[np.float64]
    motion_ratio: NDArray[np.float64]
    resolution: float = 1.0
    n_repaired: int = 0
    n_renormalised: int = 0

    @classmethod
    def read(cls, path: str | PathLike[str], resolution: float = 1.0) -> CliffMap:
        """Read a CLiFF-map CSV (see the module docstring) of `resolution` m cells (the
        published ATC maps': 1 m).

        A covariance that is symmetric with variances >= 0 but not positive definite
        (rounding in the file) is repaired: its eigenvalues are raised to `EIGEN_FLOOR`.

        Raises
        ------
        InputError
            ``path:line: ...`` for a row without 10 finite numbers, a cell centre off the
            grid of `resolution` m cells through the first row's centre, a covariance that
            is not symmetric or has a negative variance, a negative weight or mean speed,
            or a cell whose weights sum to 0. Weights that do not sum to 1 in a cell are rescaled.
        """
        p = Path(path)
        if not (np.isfinite(resolution) and resolution > 0):
            raise InputError(f"resolution: expected a cell side > 0 m, got {resolution!r}")
        values, lines = read_table(p, 10, COLUMNS, delimiter=",")
        # every centre on the grid of the first one: a wrong resolution would otherwise
        # merge or split cells without a word
        steps = (values[:, :2] - values[0, :2]) / resolution
        off = np.any(np.abs(steps - np.round(steps)) > 1e-6, axis=1)
        if np.any(off):
            i = int(np.flatnonzero(off)[0])
            raise file_error(
                p,
                int(lines[i]),
                f"cell centre ({values[i, 0]:g}, {values[i, 1]:g}) is not on the grid of "
                f"{resolution:g} m cells through the first row's ({values[0, 0]:g}, "
                f"{values[0, 1]:g}); expected the map's cell side as the resolution",
            )
        cov = values[:, 4:8].reshape(-1, 2, 2)
        asym = np.abs(cov[:, 0, 1] - cov[:, 1, 0]) > 1e-9 * (1 + np.abs(cov[:, 0, 1]))
        bad = asym | (cov[:, 0, 0] < 0) | (cov[:, 1, 1] < 0)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise file_error(
                p,
                int(lines[i]),
                "expected a symmetric covariance with variances >= 0, got "
                f"[[{cov[i, 0, 0]:g}, {cov[i, 0, 1]:g}], [{cov[i, 1, 0]:g}, {cov[i, 1, 1]:g}]]",
            )
        # Published maps round their covariances to a few digits, which leaves some nearly
        # singular (even all-zero) ones with a determinant <= 0: their eigenvalues are
        # raised to EIGEN_FLOOR (a documented repair, counted in `n_repaired`).
        eig, vec = np.linalg.eigh(cov)
        low = eig.min(axis=1) < EIGEN_FLOOR
        eig = np.maximum(eig, EIGEN_FLOOR)
        cov = np.where(low[:, None, None], (vec * eig[:, None, :]) @ vec.transpose(0, 2, 1), cov)
        if np.any(values[:, 8] < 0):
            i = int(np.flatnonzero(values[:, 8] < 0)[0])
            raise file_error(p, int(lines[i]), f"expected a weight >= 0, got {values[i, 8]:g}")
        if np.any(values[:, 2] < 0):
            i = int(np.flatnonzero(values[:, 2] < 0)[0])
            raise file_error(
                p, int(lines[i]), f"expected a mean speed >= 0 m/s, got {values[i, 2]:g}"
            )
        out = cls(
            values[:, :2],
            values[:, 2:4],
            cov,
            values[:, 8],
            values[:, 9],
            resolution,
            int(np.count_nonzero(low)),
        )
        # Weights are renormalised per cell (a documented repair: in some cells of the
        # published ATC maps they sum to less than 1), counted in `n_renormalised`.
        _, inverse = np.unique(out._keys(out.center), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        sums = np.bincount(inverse, weights=out.weight)
        if np.any(sums <= 0):
            i = int(np.flatnonzero(sums[inverse] <= 0)[0])
            raise file_error(p, int(lines[i]), "expected a cell's weights to sum to more than 0")
        off = np.abs(sums - 1.0) > 1e-3
        weight = out.weight / sums[inverse]
        return replace(out, weight=weight, n_renormalised=int(np.count_nonzero(off)))

    @property
    def _offset(self) -> NDArray[np.float64]:
        """Where the cell centres sit within a cell's width (0 for integer centres)."""
        return np.mod(self.center[0], self.resolution) if len(self.center) else np.zeros(2)

    def _keys(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        """Integer cell keys of points (the cell whose centre is nearest), shape (N, 2);
        the centres' own offset is taken out first, so half-integer centres (a crowdmap
        grid through the origin) get distinct keys too."""
        return np.floor((xy - self._offset) / self.resolution + 0.5).astype(np.int64)

    def reference_speed(self) -> tuple[float, float]:
        """Map-wide speed (mean, std), m/s: the components' moments pooled with weights
        weight x motion_ratio (for the fallback density), the std at least `SPEED_STD_MIN`."""
        n = self.weight * np.maximum(self.motion_ratio, 0.0)
        if n.sum() <= 0:
            n = self.weight
        mean = float(np.sum(n * self.mean[:, 0]) / n.sum())
        var = np.sum(n * (self.covariance[:, 0, 0] + (self.mean[:, 0] - mean) ** 2)) / n.sum()
        return mean, max(float(np.sqrt(var)), SPEED_STD_MIN)

    def mapped(self, xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point (N, 2), m, lies in a cell with components."""
        p = as_array(xy, "xy", ncols=2)
        known = {tuple(k) for k in self._keys(self.center).tolist()}
        return np.array([tuple(k) in known for k in self._keys(p).tolist()], dtype=bool)

    def log_density(
        self, xy: ArrayLike, speed: ArrayLike, angle: ArrayLike, concentration: float = 0.0
    ) -> NDArray[np.float64]:
        """Log density of movements' (speed, direction) under the mixture of the cell each
        starts in (see the module docstring), per (m/s rad).

        Parameters
        ----------
        xy
            Start positions, shape (N, 2), m.
        speed, angle
            Shape (N,): m/s and rad (any 2 pi range).
        concentration
            alpha >= 0: with alpha > 0, a cell's density is (n p_c + alpha p_ref) /
            (n + alpha), the Dirichlet-process predictive of
            `crowdmap.flowmap.FlowMap.log_density`, with n the mean motion_ratio of the
            cell's rows (a count-like value in the published maps) and p_ref the
            fallback. 0: the mixture alone.

        Returns
        -------
        ndarray, shape (N,)
            Natural log; the fallback density outside the mapped cells.
        """
        alpha = check_concentration(concentration)
        p, v, a = movement_arrays(xy, speed, angle)
        mean, std = self.reference_speed()
        out = truncated_normal_logpdf(v, mean, std) - np.log(2 * np.pi)  # FlowMap's fallback
        comp_keys = self._keys(self.center)
        cells, owner = np.unique(comp_keys, axis=0, return_inverse=True)
        owner = owner.ravel()
        # each point's cell among the mapped cells (-1 if none)
        lookup = {tuple(c): i for i, c in enumerate(cells.tolist())}
        where = np.array([lookup.get(tuple(k), -1) for k in self._keys(p).tolist()])
        inv = np.linalg.inv(self.covariance)
        log_norm = -np.log(2 * np.pi) - 0.5 * np.log(np.linalg.det(self.covariance))
        for cell in np.unique(where[where >= 0]):
            pts = np.flatnonzero(where == cell)
            comps = np.flatnonzero(owner == cell)
            ds = v[pts, None] - self.mean[None, comps, 0]  # (n, c)
            da = wrap_angle(a[pts, None] - self.mean[None, comps, 1])
            terms = []
            for k in (-1, 0, 1):
                dak = da + 2 * np.pi * k
                q = (
                    inv[comps, 0, 0] * ds * ds
                    + (inv[comps, 0, 1] + inv[comps, 1, 0]) * ds * dak
                    + inv[comps, 1, 1] * dak * dak
                )
                terms.append(log_norm[comps] - 0.5 * q)
            with np.errstate(divide="ignore"):
                per_comp = logsumexp(np.stack(terms), axis=0) + np.log(self.weight[comps])
                mixture = logsumexp(per_comp, axis=1)
            n = max(float(np.mean(self.motion_ratio[comps])), 0.0)
            out[pts] = dirichlet_predictive(mixture, out[pts], n, alpha)
        return out

    def to_flow_map(self) -> FlowMap:
        """The map's directions as a crowdmap `FlowMap` (mode angle, speed, weight; the
        direction spread as kappa = 1 / cov_aa), for the paper's q̂ and q; cell counts
        are the motion ratios, rounded. The grid's lines lie half a cell from the
        centres."""
        from crowdmap.grid import Grid

        res = self.resolution
        keys = self._keys(self.center)
        lo, hi = keys.min(axis=0), keys.max(axis=0)
        x0, y0 = self._offset + (lo - 0.5) * res
        origin = (float(x0), float(y0))
        rows_cols = (int(hi[1] - lo[1] + 1), int(hi[0] - lo[0] + 1))
        n_cells = rows_cols[0] * rows_cols[1]
        if n_cells * 8 * 8 > MAX_MAP_BYTES:  # 8 layers of at least one slot each
            raise InputError(
                f"CLiFF-map: its centres span {rows_cols[1] * res:.3g} x "
                f"{rows_cols[0] * res:.3g} m, a grid of {n_cells:.3g} cells, above the "
                f"{MAX_MAP_BYTES / 1e9:g} GB limit of a map (a centre far from the others "
                "may be an error in the file)"
            )
        grid = Grid(origin, res, rows_cols)
        rows, cols, _ = grid.cell_of(self.center)
        cells, slot = np.unique(np.column_stack((rows, cols)), axis=0, return_inverse=True)
        slot = slot.ravel()
        rank = np.zeros(len(slot), dtype=np.int64)
        for s in range(len(cells)):
            idx = np.flatnonzero(slot == s)
            rank[idx] = np.arange(len(idx))
        k = int(rank.max()) + 1
        shape = (*grid.shape, k)
        angle, speed, weight = (np.full(shape, np.nan) for _ in range(3))
        kappa, speed_std = np.full(shape, np.nan), np.full(shape, np.nan)
        count = np.zeros(shape, dtype=np.int64)
        cell_count = np.zeros(grid.shape, dtype=np.int64)
        angle[rows, cols, rank] = wrap_angle(self.mean[:, 1])
        speed[rows, cols, rank] = self.mean[:, 0]
        weight[rows, cols, rank] = self.weight
        kappa[rows, cols, rank] = 1.0 / self.covariance[:, 1, 1]
        speed_std[rows, cols, rank] = np.sqrt(self.covariance[:, 0, 0])
        ratio = np.round(np.maximum(self.motion_ratio, 1.0)).astype(np.int64)
        count[rows, cols, rank] = np.round(self.weight * ratio).astype(np.int64)
        cell_count[rows, cols] = ratio
        return FlowMap(
            grid,
            angle,
            speed,
            weight,
            count,
            cell_count,
            {"source": "CLiFF-map"},
            kappa,
            speed_std,
        )


def cliff_components(flow_map: FlowMap) -> tuple[NDArray[np.int64], ...]:
    """(rows, cols, slots) of the modes `write_cliff` writes: those with a direction and a
    speed. Raises `InputError` if there is none, so a caller can check before it writes
    anything else."""
    present = ~np.isnan(flow_map.mode_angle) & np.isfinite(flow_map.mode_speed)
    r, c, k = np.nonzero(present)
    if r.size == 0:
        raise InputError("flow map: no cell has a mode with a speed to write as a CLiFF-map")
    return r, c, k


def write_cliff(flow_map: FlowMap, path: str | PathLike[str]) -> Path:
    """Write a crowdmap map as a CLiFF-map CSV (see the module docstring); cells without
    modes are left out. The file is written to a temporary name and renamed, so a failure
    leaves no partial file. Returns the path."""
    out = Path(path)
    if out.is_dir():
        raise InputError(f"{out}: is a folder (expected a CLiFF-map CSV file to write)")
    r, c, k = cliff_components(flow_map)
    centres = flow_map.grid.cell_centers()[r, c]
    kappa = np.nan_to_num(_filled(flow_map.mode_kappa)[r, c, k], nan=1.0)
    sd = np.nan_to_num(_filled(flow_map.mode_speed_std)[r, c, k], nan=0.1)
    rows = np.column_stack(
        (
            centres,
            flow_map.mode_speed[r, c, k],
            flow_map.mode_angle[r, c, k],
            np.maximum(sd, 1e-3) ** 2,
            np.zeros(r.size),
            np.zeros(r.size),
            1.0 / np.maximum(kappa, 1e-6),
            flow_map.mode_weight[r, c, k],
            flow_map.cell_count[r, c].astype(np.float64),
        )
    )
    # 10 significant digits keep a centre on its grid (checked when read) far from 0
    atomic_write(out, lambda f: np.savetxt(f, rows, delimiter=",", fmt="%.10g"))
    return out
