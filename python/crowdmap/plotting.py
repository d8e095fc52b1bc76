"""Figures: flow maps as arrows, per-cell losses as heatmaps, optionally over a camera frame.

Functions return a `matplotlib.figure.Figure` built without pyplot, so they work headless
and never open windows; save with ``fig.savefig(path)``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from crowdmap._files import check_writable
from crowdmap._validation import as_array
from crowdmap.errors import InputError, file_error
from crowdmap.flowmap import FlowMap, require_flow_map
from crowdmap.grid import Grid

# Longest arrow, as a fraction of the cell side (arrows start at the cell centre).
_ARROW_FRACTION = 0.9


def check_figure_path(path: str | PathLike[str], option: str = "figure") -> Path:
    """`path` if matplotlib can write an image of its type there, else a one-line
    InputError naming `option` (see `crowdmap._files.check_writable`).

    Call it before long work, so a typo in an output name fails at once.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    p = check_writable(Path(path), option)
    kinds = FigureCanvasBase.get_supported_filetypes()
    if p.suffix.lower().lstrip(".") not in kinds:
        raise InputError(
            f"{option} {p}: cannot write a figure of type {p.suffix or '(none)'!r}; "
            f"use one of {', '.join('.' + k for k in sorted(kinds))}"
        )
    return p


def read_homography(path: str | PathLike[str]) -> NDArray[np.float64]:
    """Read a 3x3 image-to-world homography (the datasets' ``H.txt``).

    As in ETH/UCY, it maps homogeneous pixel coordinates (row, column, 1) to world
    (x, y, 1) in metres.

    Raises
    ------
    InputError
        If the file does not hold 9 finite numbers or the matrix is singular.
    """
    p = Path(path)
    try:
        h = np.loadtxt(p, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise file_error(p, None, f"expected a 3x3 homography matrix ({exc})") from None
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise file_error(p, None, f"expected a 3x3 matrix of finite numbers, got shape {h.shape}")
    if abs(np.linalg.det(h)) < 1e-15:
        raise file_error(p, None, "the homography is singular")
    return h


def warp_to_world(
    image: ArrayLike,
    homography: ArrayLike,
    extent: tuple[float, float, float, float],
    pixels: int = 800,
) -> NDArray[np.float64]:
    """Resample a camera image onto a world-aligned raster (nearest neighbour).

    Parameters
    ----------
    image
        Shape (H, W) or (H, W, C): the camera frame.
    homography
        3x3, homogeneous image pixel (row, column, 1) to world (x, y, 1), metres: the
        ETH/UCY ``H.txt`` convention (checked by drawing the recorded tracks over
        ``reference.png``). For a homography of (column, row), swap its first two columns.
    extent
        (x_min, y_min, x_max, y_max) of the raster, metres.
    pixels
        Raster size along its longer side.

    Returns
    -------
    ndarray, shape (rows, cols, C) or (rows, cols)
        Row 0 is the raster's *southern* edge (draw with ``origin="lower"``); NaN (or
        transparent for RGBA) where the world point falls outside the image.
    """
    img = np.asarray(image, dtype=np.float64)
    h = as_array(homography, "homography")
    if h.shape != (3, 3):
        raise InputError(f"homography: expected shape (3, 3), got {h.shape}")
    x0, y0, x1, y1 = (float(v) for v in extent)
    if not (np.isfinite([x0, y0, x1, y1]).all() and x1 > x0 and y1 > y0):
        raise InputError(f"extent: expected finite (x_min, y_min, x_max, y_max), got {extent}")
    if isinstance(pixels, bool) or not isinstance(pixels, int) or pixels < 1:
        raise InputError(f"pixels: expected an integer >= 1, got {pixels!r}")
    if img.ndim not in (2, 3):
        raise InputError(f"image: expected shape (H, W) or (H, W, C), got {img.shape}")
    scale = max(x1 - x0, y1 - y0) / pixels
    xs = np.arange(x0, x1, scale) + scale / 2
    ys = np.arange(y0, y1, scale) + scale / 2
    gx, gy = np.meshgrid(xs, ys)
    world = np.stack((gx.ravel(), gy.ravel(), np.ones(gx.size)))
    uvw = np.linalg.solve(h, world)
    row = np.round(uvw[0] / uvw[2]).astype(np.int64)
    col = np.round(uvw[1] / uvw[2]).astype(np.int64)
    inside = (row >= 0) & (row < img.shape[0]) & (col >= 0) & (col < img.shape[1])
    shape = (ys.size, xs.size, *img.shape[2:])
    out = np.full((gx.size, *img.shape[2:]), np.nan)
    out[inside] = img[row[inside], col[inside]]
    out = out.reshape(shape)
    if img.ndim == 3:
        # RGB(A) with NaN outside: make those pixels transparent instead.
        alpha = np.where(np.isnan(out[..., 0]), 0.0, 1.0)[..., None]
        out = np.concatenate((np.nan_to_num(out[..., :3]), alpha), axis=-1)
        if out.max() > 1.0:
            out[..., :3] /= 255.0
    return out


def plot_flow_map(
    flow_map: FlowMap,
    arrow_length: str = "weight",
    background: ArrayLike | None = None,
    homography: ArrayLike | None = None,
    title: str | None = None,
) -> Figure:
    """Arrows for every mode of every cell, coloured by direction.

    Each arrow starts at its cell's centre; its length is the mode's weight
    (``arrow_length="weight"``) or its speed relative to the fastest mode
    (``"speed"``), times 0.9 cell sides. Cells are shaded by how many observations they
    received.

    Parameters
    ----------
    flow_map
        The map.
    arrow_length
        ``"weight"`` or ``"speed"``.
    background
        Optional camera image (H, W[, C]) drawn under the arrows; needs `homography`.
    homography
        3x3 homography of `background`, pixel (row, column) to world (see `warp_to_world`).
    title
        Figure title; defaults to the map's size and mode count.
    """
    require_flow_map(flow_map)
    if arrow_length not in ("weight", "speed"):
        raise InputError(f"arrow_length: expected 'weight' or 'speed', got {arrow_length!r}")
    if (background is None) != (homography is None):
        raise InputError("background and homography: give both or neither")
    grid = flow_map.grid
    fig = Figure(figsize=_figsize(grid), layout="constrained")
    ax = fig.add_subplot()
    x0, y0, x1, y1 = grid.extent
    if background is not None and homography is not None:
        raster = warp_to_world(background, homography, grid.extent)
        ax.imshow(raster, extent=(x0, x1, y0, y1), origin="lower", cmap="gray", zorder=0)
    else:
        counts = np.where(flow_map.cell_count > 0, flow_map.cell_count, np.nan)
        shade = ax.imshow(
            np.log10(counts),
            extent=(x0, x1, y0, y1),
            origin="lower",
            cmap="Greys",
            alpha=0.5,
            zorder=0,
        )
        fig.colorbar(shade, ax=ax, label="log10 observations per cell", shrink=0.8)
    present = ~np.isnan(flow_map.mode_angle)
    centers = np.broadcast_to(grid.cell_centers()[:, :, None, :], (*present.shape, 2))[present]
    angle = flow_map.mode_angle[present]
    if arrow_length == "weight":
        length = flow_map.mode_weight[present]
    else:
        speed = flow_map.mode_speed[present]
        length = speed / np.nanmax(speed) if speed.size and np.nanmax(speed) > 0 else speed
    length = length * _ARROW_FRACTION * grid.resolution
    arrows = ax.quiver(
        centers[:, 0],
        centers[:, 1],
        length * np.cos(angle),
        length * np.sin(angle),
        np.mod(angle, 2 * np.pi),
        cmap="hsv",
        clim=(0, 2 * np.pi),
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.004,
        zorder=2,
    )
    bar = fig.colorbar(arrows, ax=ax, label="direction (deg, CCW from +x)", shrink=0.8)
    bar.set_ticks(
        np.deg2rad([0, 90, 180, 270, 360]).tolist(), labels=["0", "90", "180", "270", "360"]
    )
    _world_axes(ax, grid)
    n_cells = int(np.sum(flow_map.n_modes > 0))
    ax.set_title(
        title
        or f"crowd-flow map: {n_cells} cells with flow, {int(present.sum())} modes, "
        f"{grid.resolution:g} m cells (arrow length = {arrow_length})"
    )
    return fig


def plot_loss_heatmap(
    loss: ArrayLike,
    grid: Grid,
    title: str | None = None,
    unmapped: ArrayLike | None = None,
) -> Figure:
    """Heatmap of a per-cell loss (for example 1 - q_hat from `crowdmap.metrics.map_quality`).

    Parameters
    ----------
    loss
        Shape ``grid.shape``, values in [0, 1], NaN where undefined (drawn blank).
    grid
        The grid the loss lives on.
    title
        Figure title (default: the mean loss).
    unmapped
        Optional boolean mask of ``grid.shape``: cells the map has nothing for
        (`MapQuality.unmapped`), drawn grey instead of in the colour of their loss, so
        that "not mapped" is not mistaken for "wrong".
    """
    arr = np.asarray(loss, dtype=np.float64)
    if arr.shape != grid.shape:
        raise InputError(f"loss: expected shape {grid.shape}, got {arr.shape}")
    fig = Figure(figsize=_figsize(grid), layout="constrained")
    ax = fig.add_subplot()
    x0, y0, x1, y1 = grid.extent
    shown = arr
    label = "loss 1 - q_hat (white: undefined)"
    if unmapped is not None:
        mask = np.asarray(unmapped, dtype=bool)
        if mask.shape != grid.shape:
            raise InputError(f"unmapped: expected shape {grid.shape}, got {mask.shape}")
        shown = np.where(mask, np.nan, arr)
        grey = np.where(mask, 1.0, np.nan)
        ax.imshow(grey, extent=(x0, x1, y0, y1), origin="lower", cmap="Greys", vmin=0, vmax=2.5)
        label = "loss 1 - q_hat (grey: not mapped, white: undefined)"
    im = ax.imshow(shown, extent=(x0, x1, y0, y1), origin="lower", cmap="RdYlGn_r", vmin=0, vmax=1)
    fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    _world_axes(ax, grid)
    ax.set_title(title or f"map loss per cell (mean {np.nanmean(arr):.3f})")
    return fig


def _world_axes(ax: Axes, grid: Grid) -> None:
    x0, y0, x1, y1 = grid.extent
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _figsize(grid: Grid) -> tuple[float, float]:
    rows, cols = grid.shape
    aspect = rows / cols
    width = 9.0
    return (width, float(np.clip(width * aspect * 0.85 + 1.2, 3.0, 14.0)))
