"""Figures: they draw what the map holds, headless, over a camera frame when asked."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from crowdmap import CrowdMapper, InputError, observations_from_tracks
from crowdmap.datasets.synthetic import two_lane_corridor
from crowdmap.metrics import map_quality
from crowdmap.plotting import plot_flow_map, plot_loss_heatmap, read_homography, warp_to_world
from matplotlib.figure import Figure


@pytest.fixture(scope="module")
def corridor_map():
    obs = observations_from_tracks(two_lane_corridor(n_pedestrians=120))
    return CrowdMapper(extent=(0, 0, 20, 3)).fit(obs).flow_map()


def test_flow_map_figure_has_one_arrow_per_mode(corridor_map, tmp_path):
    for length in ("weight", "speed"):
        fig = plot_flow_map(corridor_map, arrow_length=length)
        assert isinstance(fig, Figure)
        quiver = next(c for c in fig.axes[0].collections if hasattr(c, "U"))
        assert quiver.U.size == int(corridor_map.n_modes.sum())
        # Arrows point along the modes' directions (the same order as the map's modes).
        present = ~np.isnan(corridor_map.mode_angle)
        drawn = np.arctan2(quiver.V, quiver.U)
        np.testing.assert_allclose(np.cos(drawn - corridor_map.mode_angle[present]), 1.0, atol=1e-9)
        fig.savefig(tmp_path / f"{length}.png")
        assert (tmp_path / f"{length}.png").stat().st_size > 5_000


def test_warp_to_world_places_pixels_by_the_homography():
    # 10 x 20 image; H maps (row, col, 1) to the pixel centre's world (x, y) =
    # ((col + 0.5) / 10, (row + 0.5) / 10), so raster cells of 0.1 m line up with pixels.
    image = np.zeros((10, 20))
    image[2, 15] = 1.0
    h = np.array([[0.0, 0.1, 0.05], [0.1, 0.0, 0.05], [0.0, 0.0, 1.0]])
    raster = warp_to_world(image, h, (0.0, 0.0, 2.0, 1.0), pixels=20)
    rows, cols = np.nonzero(raster == 1.0)
    # World (1.55, 0.25): column 15 of 20 along x, row 2 of 10 along y (row 0 = south).
    assert list(zip(rows, cols, strict=True)) == [(2, 15)]


@pytest.mark.parametrize(
    ("extent", "pixels", "image", "says"),
    [
        ((0.0, 0.0, 0.0, 1.0), 20, np.zeros((4, 4)), "extent: expected finite"),
        ((0.0, 0.0, 2.0, np.nan), 20, np.zeros((4, 4)), "extent: expected finite"),
        ((0.0, 0.0, 2.0, 1.0), 0, np.zeros((4, 4)), "pixels: expected an integer >= 1"),
        ((0.0, 0.0, 2.0, 1.0), 20, np.zeros(4), r"image: expected shape \(H, W\)"),
    ],
)
def test_warp_to_world_refuses_an_empty_extent_or_raster(extent, pixels, image, says):
    with pytest.raises(InputError, match=says):
        warp_to_world(image, np.eye(3), extent, pixels=pixels)


def test_background_needs_a_homography(corridor_map):
    with pytest.raises(InputError, match="both"):
        plot_flow_map(corridor_map, background=np.zeros((4, 4)))


def test_read_homography_rejects_bad_files(tmp_path):
    bad = tmp_path / "H.txt"
    bad.write_text("1 0\n0 1\n")
    with pytest.raises(InputError, match="3x3"):
        read_homography(bad)
    bad.write_text("0 0 0\n0 0 0\n0 0 0\n")
    with pytest.raises(InputError, match="singular"):
        read_homography(bad)


def test_loss_heatmap_tells_unmapped_from_wrong(corridor_map):
    """A map that knows nothing of half the corridor: those cells have loss 1 and are
    drawn grey, not in the red of a totally wrong cell; the mapped half keeps its
    colours."""
    half = corridor_map.grid.cell_centers()[..., 0] < np.median(
        corridor_map.grid.cell_centers()[..., 0]
    )
    gone = half[..., None]
    blind = replace(
        corridor_map,
        mode_angle=np.where(gone, np.nan, corridor_map.mode_angle),
        mode_speed=np.where(gone, np.nan, corridor_map.mode_speed),
        mode_weight=np.where(gone, np.nan, corridor_map.mode_weight),
        mode_count=np.where(gone, 0, corridor_map.mode_count),
        mode_kappa=None,
        mode_speed_std=None,
    )
    quality = map_quality(blind, corridor_map)
    has = corridor_map.n_modes > 0
    assert quality.unmapped.any() and np.array_equal(quality.unmapped, half & has)
    assert np.all(quality.loss[quality.unmapped] == 1.0)
    fig = plot_loss_heatmap(quality.loss, corridor_map.grid, unmapped=quality.unmapped)
    ax = fig.axes[0]
    grey, colour = (im.get_array() for im in ax.get_images())
    # the coloured layer leaves unmapped cells out, the grey layer shows only them
    assert np.all(
        np.ma.getmaskarray(colour)[quality.unmapped] | np.isnan(colour.data)[quality.unmapped]
    )
    assert np.array_equal(~np.isnan(np.ma.filled(grey, np.nan)), quality.unmapped)
    assert "not mapped" in fig.axes[1].get_ylabel()
    with pytest.raises(InputError, match="shape"):
        plot_loss_heatmap(quality.loss[:1], corridor_map.grid)
    with pytest.raises(InputError, match="unmapped"):
        plot_loss_heatmap(quality.loss, corridor_map.grid, unmapped=quality.unmapped[:1])
