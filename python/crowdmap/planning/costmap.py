"""The planning costmap: layers on one grid and the paper's move cost (its Algorithm 1).

Layers
------
- **static**: cells a robot of the given radius cannot occupy: occupancy from a scene or a
  ROS map_server map, inflated by the robot radius (a cell is blocked when its centre is
  closer than ``inflation`` to an occupied cell's centre);
- **flow**: each cell's crowd-flow modes from a `crowdmap.flowmap.FlowMap` (sampled at the
  cell centre, so the two grids need not match), and whether anyone was ever seen there;
- **live** (optional, passed to `Costmap.move_costs`): flow measured by the robot
  recently, blended with the mapped modes in the cells it covers, by how much of it was
  seen there (see `LiveFlow`).

Move cost
---------
For a move v (one of the 8 neighbours, |v| = resolution or resolution x sqrt 2 metres) out
of cell p whose modes are unit directions u_i with weights w_i (the share of the cell's
movements in mode i, summing to 1)::

    f_i  = w_i u_i                          (weighted mode vectors)
    RC   = sum_i v . (-f_i)                 (resistance: moving against the flow)
    LC   = sum_i |v x f_i|                  (lubrication: moving across it)
    cost = max(|v| + w_rc RC + w_lc LC, c_min |v|)

with w_rc = 1.0 and w_lc = 0.5 (the paper's). Going with a one-mode cell gives
|v| - |v| = 0, so the clamp at c_min |v| (c_min > 0) keeps every cost positive and makes
``c_min`` x octile distance an admissible, consistent heuristic (`Costmap.h_scale`). Cells
where nobody was ever seen cost ``(1 + unobserved_penalty) |v|`` (``inf`` blocks them);
cells with people seen but no flow (everyone standing) cost |v|. With a localizability
layer (`Costmap.build`'s ``sensing_range``: a robot that localizes by the crowd), a move
out of a cell from which fewer than ``localizability_rate`` mapped movements per second
are expected in sensing range costs ``localizability_penalty (1 - E / rate) |v|`` more
(E the cell's `Costmap.localizability`): the planner keeps the robot where its localizer
has flow to match, as coastal navigation keeps a laser-localized robot near walls (N. Roy,
W. Burgard, D. Fox and S. Thrun, "Coastal navigation: mobile robot navigation with
uncertainty in dynamic environments", ICRA 1999). Moves into or out of a
blocked cell, and diagonal moves that cut the corner of a blocked cell, cost ``inf``; with
an infinite penalty the unseen cells count as blocked (the flow-only mode).

Live blending
-------------
RC and LC are linear in the mode vectors, so a cell where the live layer has seen n
person-seconds of movement uses ``beta RC_live + (1 - beta) RC_map`` (and the same for
LC and for the unobserved penalty) with ``beta = n / (n + live_prior)``: one passer-by
nudges the mapped flow, a stream of people walking against it overrides it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from crowdmap._config import NonNegative, NonNegativeOrInf, Positive, PositiveShare, settings
from crowdmap._validation import as_array, positive
from crowdmap.errors import InputError
from crowdmap.flowmap import FlowMap, require_flow_map
from crowdmap.grid import Grid

#: (row, col) offsets of the 8 moves, in the Rust core's direction order.
OFFSETS = np.array(
    [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64
)

#: `Costmap.build`'s blocking radius by default, m: a 0.2 m robot and a 0.1 m margin.
DEFAULT_INFLATION = 0.3


#: The A* / D* Lite heuristics: c_min x octile distance (admissible), or the paper's
#: plain octile distance.
HEURISTICS = ("admissible", "paper")


@settings
class CostParams:
    """Weights of the move cost (see the module docstring).

    Attributes
    ----------
    w_rc, w_lc
        Resistance and lubrication weights (the paper's 1.0 and 0.5).
    c_min
        Lower bound of a move's cost per metre, > 0.
    unobserved_penalty
        Extra cost per metre in cells where nobody was ever seen; ``inf`` blocks them.
    live_prior
        Person-seconds of live observation at which a cell's live flow weighs as much as
        its mapped flow (see "Live blending"), > 0.
    localizability_penalty, localizability_rate
        Extra cost per metre where the costmap's localizability layer expects fewer than
        `localizability_rate` mapped movements per second in sensing range (see the
        module docstring); a penalty of 0 turns it off. The penalty weighs as much as
        `unobserved_penalty` (nothing to localize by costs as much as nothing seen); the
        rate is one moving person in range. Both were set for these reasons and checked
        on tuning seeds with ``benchmarks/map_seed_spread.py`` (see the README).
    heuristic
        ``"admissible"`` (c_min x octile distance: searches are optimal) or ``"paper"``
        (plain octile distance, inadmissible once flow makes moves cheaper than their
        length).
    """

    w_rc: NonNegative = 1.0
    w_lc: NonNegative = 0.5
    c_min: PositiveShare = 0.2
    unobserved_penalty: NonNegativeOrInf = 1.0
    live_prior: Positive = 5.0
    localizability_penalty: NonNegative = 1.0
    localizability_rate: Positive = 1.0
    heuristic: str = "admissible"

    def __post_init__(self) -> None:
        if self.heuristic not in HEURISTICS:
            raise InputError(f"heuristic: expected 'admissible' or 'paper', got {self.heuristic!r}")


@dataclass(frozen=True)
class LiveFlow:
    """Flow the robot measured itself: each recent observation is a mode of its cell with
    its share of the cell's observation weight, so opposite flows cancel in the resistance
    term but not in the lubrication term, as mapped modes would.

    Attributes
    ----------
    seen : (rows, cols) bool
        Cells with at least one observation.
    weight : (rows, cols)
        The observations' summed weight per cell, person-seconds (0 where not seen).
    mean_direction : (rows, cols, 2)
        Mean of the observations' unit directions (standing people count as 0), world
        frame; 0 where not seen.
    mean_abs_sin : (rows, cols, 8)
        Mean over the observations of |sin| of the angle between each move direction and
        the observation (0 for standing people).
    """

    seen: NDArray[np.bool_]
    weight: NDArray[np.float64]
    mean_direction: NDArray[np.float64]
    mean_abs_sin: NDArray[np.float64]

    @classmethod
    def from_observations(
        cls,
        grid: Grid,
        observations: ArrayLike,
        dt: float = 1.0,
        min_speed: float = 0.2,
        weights: ArrayLike | None = None,
    ) -> LiveFlow:
        """Bin recent movements into `grid`.

        Parameters
        ----------
        grid
            The costmap's grid.
        observations
            Shape (N, 4): crowdmap observations [x, y, l, theta] in the world frame (start
            position m, distance walked in `dt` m, direction rad), as
            `crowdmap.observations.robot_to_world_observations` gives. Slower than
            `min_speed` (m/s) counts as standing. Starts off the grid are ignored.
        dt
            The observations' window, s.
        weights
            Shape (N,): each observation's weight, person-seconds (default 1). A tracker
            reporting every person's last-second movement at f Hz gives each 1 / (f dt),
            since its windows overlap.
        """
        obs = as_array(observations, "observations", ncols=4)
        if weights is None:
            wts = np.ones(len(obs))
        else:
            wts = as_array(weights, "weights")
            if wts.shape != (len(obs),) or np.any(wts < 0):
                raise InputError(
                    f"weights: expected {len(obs)} weights >= 0, got shape {wts.shape}"
                )
        p = obs[:, :2]
        moving = (obs[:, 2] / positive(dt, "dt") >= min_speed)[:, None]
        v = np.column_stack((np.cos(obs[:, 3]), np.sin(obs[:, 3])))
        rows, cols, inside = grid.cell_of(p)
        flat = rows[inside] * grid.shape[1] + cols[inside]
        w = wts[inside]
        unit = np.where(moving, v, 0.0)[inside] * w[:, None]
        size = grid.shape[0] * grid.shape[1]
        n = np.bincount(flat, weights=w, minlength=size).astype(np.float64, copy=False)
        seen = n > 0
        denom = np.where(seen, n, 1.0)
        direction = np.stack(
            [np.bincount(flat, weights=unit[:, k], minlength=size) / denom for k in range(2)],
            axis=-1,
        )
        moves = OFFSETS[:, ::-1] / np.linalg.norm(OFFSETS, axis=1)[:, None]  # (8, 2) unit
        sines = np.abs(unit[:, None, 0] * moves[:, 1] - unit[:, None, 1] * moves[:, 0])
        abs_sin = np.stack(
            [np.bincount(flat, weights=sines[:, d], minlength=size) / denom for d in range(8)],
            axis=-1,
        )
        shape = grid.shape
        return cls(
            seen.reshape(shape),
            n.reshape(shape),
            direction.reshape(*shape, 2),
            abs_sin.reshape(*shape, 8),
        )


@dataclass(frozen=True)
class Costmap:
    """Layers on one grid (see the module docstring); immutable, so planners can share it.

    Build one with `Costmap.build`. Attributes are arrays of shape ``grid.shape``
    (``modes`` has a trailing (K, 2)); treat them as read-only (costs computed from them
    are cached).

    Attributes
    ----------
    grid
        The planning grid.
    blocked
        Static layer after inflation (all False in flow-only mode).
    mode_vectors : (rows, cols, K, 2)
        Weighted mode vectors f_i = w_i u_i of the flow layer; 0 where absent.
    observed
        Whether anyone was ever seen in the cell (flow layer).
    params
        Cost weights.
    localizability
        Movements per second a robot in the cell can expect to see of people moving
        where the flow map has modes (see `localizability_layer`); None without a
        localizability layer.
    """

    grid: Grid
    blocked: NDArray[np.bool_]
    mode_vectors: NDArray[np.float64]
    observed: NDArray[np.bool_]
    params: CostParams = field(default_factory=CostParams)
    localizability: NDArray[np.float64] | None = None

    @classmethod
    def build(
        cls,
        grid: Grid,
        occupancy: tuple[Grid, NDArray[np.bool_]] | None = None,
        flow_map: FlowMap | None = None,
        inflation: float | None = None,
        params: CostParams | None = None,
        sensing_range: float | None = None,
    ) -> Costmap:
        """Build the static and flow layers on `grid`.

        Parameters
        ----------
        grid
            The planning grid (its resolution is the search's step).
        occupancy
            (grid, occupied) of the static map, any resolution; None plans without it
            (flow-only mode: the flow map alone says where one can go, so set
            ``params.unobserved_penalty`` high or to ``inf``).
        flow_map
            The crowd-flow layer; None plans on distance alone (every cell observed,
            no modes).
        inflation
            Blocking radius around occupied cells, m (the robot radius plus a margin;
            at least half the grid resolution, so that no move crosses a thin wall).
            None: 0.3 m (a 0.2 m robot and 0.1 m to spare), or half the cell on a grid
            coarser than 0.6 m.
        params
            Cost weights.
        sensing_range
            With a `flow_map`, the range in which the robot tracks people, m: builds the
            localizability layer (`localizability_layer`) for a robot that localizes by
            the crowd. None builds none.
        """
        params = params or CostParams()
        if flow_map is not None:
            require_flow_map(flow_map)
        half = grid.resolution / 2
        if inflation is None:
            inflation = max(DEFAULT_INFLATION, half)
        if occupancy is not None and not (np.isfinite(inflation) and inflation >= half):
            raise InputError(
                f"inflation: expected at least half the {grid.resolution:g} m cell ({half:g} m) "
                f"so that no move crosses a thin wall, got {inflation!r}"
            )
        centers = grid.cell_centers().reshape(-1, 2)
        if occupancy is None:
            blocked = np.zeros(grid.shape, dtype=bool)
        else:
            blocked = _inflate(occupancy[0], occupancy[1], centers, inflation).reshape(grid.shape)
        if flow_map is None:
            vectors = np.zeros((*grid.shape, 1, 2))
            observed = np.ones(grid.shape, dtype=bool)
        else:
            angle, weight = flow_map.modes_at(centers)
            present = ~np.isnan(angle)
            w = np.where(present, weight, 0.0)
            a = np.where(present, angle, 0.0)
            vectors = np.stack((w * np.cos(a), w * np.sin(a)), axis=-1)
            vectors = vectors.reshape(*grid.shape, -1, 2)
            r, c, inside = flow_map.grid.cell_of(centers)
            observed = (inside & (flow_map.cell_count[r, c] > 0)).reshape(grid.shape)
        if np.isinf(params.unobserved_penalty):
            blocked = blocked | ~observed  # where nobody was seen is not known to be free
        localizability = None
        if flow_map is not None and sensing_range is not None:
            layer = localizability_layer(flow_map, positive(sensing_range, "sensing_range"))
            r, c, inside = flow_map.grid.cell_of(centers)
            localizability = np.where(inside, layer[r, c], 0.0).reshape(grid.shape)
        return cls(grid, blocked, vectors, observed, params, localizability)

    @property
    def h_scale(self) -> float:
        """Heuristic per cell step: c_min x resolution (admissible) or the resolution
        (``"paper"``)."""
        scale = self.params.c_min if self.params.heuristic == "admissible" else 1.0
        return scale * self.grid.resolution

    def move_costs(self, flow: bool = True, live: LiveFlow | None = None) -> NDArray[np.float64]:
        """Cost of every move, shape (rows, cols, 8), metres-equivalent (a new array).

        The static and flow layers' costs are computed once and cached; the live layer is
        blended into the cells it covers at each call, so a replan costs O(cells seen).

        Parameters
        ----------
        flow
            False gives plain distance (the static layer only), for a shortest-path
            planner (`live` is then ignored).
        live
            The robot's recent observations (see "Live blending" in the module docstring).
        """
        if not flow:
            return self._cached("distance", self._distance_costs).copy()
        cost = self._cached("flow", self._flow_costs).copy()
        if live is not None and live.seen.any():
            if live.seen.shape != self.grid.shape:
                raise InputError(
                    f"live: expected a layer on the costmap's grid {self.grid.shape}, "
                    f"got {live.seen.shape}"
                )
            cells = np.nonzero(live.seen)
            steps, length = self._steps()
            p = self.params
            # the mapped modes' arithmetic for one (K = 1) live mode per cell
            rc_live = -np.einsum("nx,dx->nd", live.mean_direction[cells], steps)
            lc_live = live.mean_abs_sin[cells] * length
            rc_map, lc_map = (a[cells] for a in self._cached("terms", self._flow_terms))
            beta = (live.weight[cells] / (live.weight[cells] + p.live_prior))[:, None]
            unseen = ~self.observed[cells][:, None]
            penalty = np.where(unseen, (1.0 - beta) * p.unobserved_penalty, 0.0)
            rc = beta * rc_live + (1.0 - beta) * rc_map
            lc = beta * lc_live + (1.0 - beta) * lc_map
            blended = (
                np.maximum(length * (1.0 + penalty) + p.w_rc * rc + p.w_lc * lc, p.c_min * length)
                + length * self._cached("unlocalizable", self._unlocalizable)[cells][:, None]
            )
            bad = self._cached("bad", self._bad_moves)[cells]
            cost[cells] = np.where(bad, np.inf, blended)
        return cost

    def _cached(self, name: str, compute: Callable[[], NDArray[Any]]) -> NDArray[Any]:
        """`compute()`, computed once per costmap (its layers are fixed)."""
        cache: dict[str, NDArray[Any]] = self.__dict__.setdefault("_cache", {})
        if name not in cache:
            cache[name] = compute()
        return cache[name]

    def _steps(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The 8 moves as (dx, dy) in metres, (8, 2), and their lengths (8,)."""
        steps = OFFSETS[:, ::-1].astype(np.float64) * self.grid.resolution
        return steps, np.linalg.norm(steps, axis=1)

    def _distance_costs(self) -> NDArray[np.float64]:
        _, length = self._steps()
        return self._block(np.broadcast_to(length, (*self.grid.shape, 8)).copy())

    def _flow_terms(self) -> NDArray[np.float64]:
        """RC and LC of every move, stacked (2, rows, cols, 8) (0 where no modes)."""
        steps, _ = self._steps()
        f = self.mode_vectors
        # (rows, cols, 8): sum_i v . f_i and sum_i |v x f_i| for every move
        rc = -np.einsum("rckx,dx->rcd", f, steps)
        lc = np.abs(f[..., 0, None] * steps[:, 1] - f[..., 1, None] * steps[:, 0]).sum(axis=2)
        return np.stack((rc, lc))

    def _flow_costs(self) -> NDArray[np.float64]:
        """Move costs of the static and flow layers (no live layer)."""
        _, length = self._steps()
        p = self.params
        rc, lc = self._cached("terms", self._flow_terms)
        cost = np.maximum(length + p.w_rc * rc + p.w_lc * lc, p.c_min * length)
        unseen = (1.0 + p.unobserved_penalty) * length
        extra = self._cached("unlocalizable", self._unlocalizable)[..., None] * length
        return self._block(np.where(self.observed[..., None], cost, unseen) + extra)

    def _unlocalizable(self) -> NDArray[np.float64]:
        """Extra cost per metre of leaving each cell, (rows, cols): the localizability
        penalty (0 everywhere without a layer or a penalty)."""
        p = self.params
        if self.localizability is None or p.localizability_penalty == 0:
            return np.zeros(self.grid.shape)
        short = np.clip(1.0 - self.localizability / p.localizability_rate, 0.0, 1.0)
        out: NDArray[np.float64] = p.localizability_penalty * short
        return out

    def _bad_moves(self) -> NDArray[np.bool_]:
        """(rows, cols, 8) moves `_block` forbids."""
        return np.isinf(self._block(np.zeros((*self.grid.shape, 8))))

    def _block(self, cost: NDArray[np.float64]) -> NDArray[np.float64]:
        """Set moves leaving the grid, touching a blocked cell or cutting its corner to
        inf (in place; returns `cost`)."""
        rows, cols = self.grid.shape
        padded = np.pad(self.blocked, 1, constant_values=True)
        for d, (dr, dc) in enumerate(OFFSETS):
            target = padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
            bad = self.blocked | target
            if dr != 0 and dc != 0:
                bad |= padded[1 + dr : 1 + dr + rows, 1 : 1 + cols]
                bad |= padded[1 : 1 + rows, 1 + dc : 1 + dc + cols]
            cost[..., d][bad] = np.inf
        return cost

    def cell_of(self, xy: ArrayLike, name: str) -> tuple[int, int]:
        """The (row, col) of a world point, or an `InputError` naming `name` if the point
        is off the grid."""
        p = np.asarray(xy, dtype=np.float64).reshape(1, 2)
        r, c, inside = self.grid.cell_of(p)
        if not inside[0]:
            raise InputError(
                f"{name}: ({p[0, 0]:g}, {p[0, 1]:g}) is outside the map's extent "
                f"{tuple(round(v, 3) for v in self.grid.extent)}"
            )
        return int(r[0]), int(c[0])

    def nearest_free(self, cell: tuple[int, int]) -> tuple[int, int]:
        """The free cell nearest to `cell` (itself if free)."""
        if not self.blocked[cell]:
            return cell
        if self.blocked.all():
            raise InputError("the costmap has no free cell")
        _, (ri, ci) = ndimage.distance_transform_edt(self.blocked, return_indices=True)
        return int(ri[cell]), int(ci[cell])

    def center(self, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        """World (x, y) of cell centres, shape (N, 2), for (row, col) cells (N, 2)."""
        res = self.grid.resolution
        x0, y0 = self.grid.origin
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        return np.column_stack((x0 + (cells[:, 1] + 0.5) * res, y0 + (cells[:, 0] + 0.5) * res))


def localizability_layer(flow_map: FlowMap, sensing_range: float) -> NDArray[np.float64]:
    """What a robot that localizes by the crowd can expect to see from each cell of
    `flow_map`, shape (rows, cols), movements per second: the sum, over the cells whose
    centres lie within `sensing_range` metres of the cell's centre, of each cell's
    mapped movements per second watched (`FlowMap.cell_count` / `FlowMap.coverage`),
    counting only cells with modes (a movement there is one the flow model can match).
    Cells never watched, or with unknown coverage, add nothing; walls and people hiding
    each other are not modelled."""
    coverage = flow_map.coverage
    watched = (
        np.zeros(flow_map.grid.shape) if coverage is None else np.nan_to_num(coverage, nan=0.0)
    )
    has_modes = ~np.all(np.isnan(flow_map.mode_angle), axis=2)
    rate = np.where(
        (watched > 0) & has_modes, flow_map.cell_count / np.where(watched > 0, watched, 1.0), 0.0
    )
    res = flow_map.grid.resolution
    n = int(sensing_range // res)
    dy, dx = np.mgrid[-n : n + 1, -n : n + 1] * res
    disk = (dx**2 + dy**2 <= sensing_range**2).astype(np.float64)
    out: NDArray[np.float64] = ndimage.correlate(rate, disk, mode="constant", cval=0.0)
    return out


def _inflate(
    grid: Grid, occupied: NDArray[np.bool_], points: NDArray[np.float64], radius: float
) -> NDArray[np.bool_]:
    """Whether each point lies in an occupied cell or in a cell whose centre is closer than
    `radius` to an occupied cell's centre (points off the occupancy grid count as
    blocked)."""
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.shape != grid.shape:
        raise InputError(
            f"occupancy: expected an array of shape {grid.shape}, got {occupied.shape}"
        )
    if not occupied.any():
        dist = np.full(grid.shape, np.inf)
    else:
        dist = ndimage.distance_transform_edt(~occupied) * grid.resolution
    r, c, inside = grid.cell_of(points)
    return ~inside | occupied[r, c] | (dist[r, c] < radius)
