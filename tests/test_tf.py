"""The frame tree that places recorded people: composition, interpolation, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from crowdmap.datasets.tf import TransformError, TransformTree
from scipy.spatial.transform import Rotation


def _tree() -> TransformTree:
    """map -> odom (moving), odom -> base_link (moving), base_link -> laser (static)."""
    tree = TransformTree()
    tree.add("map", "odom", 0.0, (1.0, 0.0, 0.0), Rotation.from_euler("z", 0.0).as_quat())
    tree.add("map", "odom", 2.0, (1.0, 2.0, 0.0), Rotation.from_euler("z", 1.0).as_quat())
    for t in (0.0, 1.0, 2.0):
        q = Rotation.from_euler("z", -0.5 * t).as_quat()
        tree.add("odom", "base_link", t, (t, 0.0, 0.0), q)
    laser = Rotation.from_euler("zy", [0.3, 0.1]).as_quat()
    tree.add("base_link", "laser", 5.0, (0.2, 0.0, 0.4), laser, static=True)
    return tree


def test_lookups_compose_and_invert():
    tree = _tree()
    rng = np.random.default_rng(0)
    points = rng.normal(size=(6, 3))
    for t in (0.0, 0.7, 2.0):
        there = tree.transform("map", "laser", t, points)
        np.testing.assert_allclose(tree.transform("laser", "map", t, there), points, atol=1e-12)
        # going through a frame in between changes nothing
        via = tree.transform("map", "odom", t, tree.transform("odom", "laser", t, points))
        np.testing.assert_allclose(via, there, atol=1e-12)
    np.testing.assert_allclose(tree.transform("odom", "odom", 1.0, points), points)
    assert tree.root("laser") == "map" and tree.frames == ["base_link", "laser", "map", "odom"]


def test_a_moving_edge_interpolates_between_its_samples_and_never_extrapolates():
    tree = _tree()
    # halfway from (1, 0) at yaw 0 to (1, 2) at yaw 1: (1, 1) at yaw 0.5
    rot, pos = tree.lookup("map", "odom", 1.0)
    np.testing.assert_allclose(pos, [1.0, 1.0, 0.0], atol=1e-12)
    assert rot.as_euler("zyx")[0] == pytest.approx(0.5)
    with pytest.raises(
        TransformError, match=r"'odom' -> 'base_link' at 2.5 s, outside its transforms \(0 to 2 s\)"
    ):
        tree.lookup("laser", "map", 2.5)
    assert tree.lookup("base_link", "laser", 99.0)[1] == pytest.approx([0.2, 0.0, 0.4])  # static


def test_a_tree_refuses_what_tf_refuses():
    tree = _tree()
    q = (0.0, 0.0, 0.0, 1.0)
    with pytest.raises(TransformError, match="'laser' has two parents, 'base_link' and 'map'"):
        tree.add("map", "laser", 0.0, (0, 0, 0), q)
    with pytest.raises(TransformError, match="'map' would be its own ancestor via 'laser'"):
        tree.add("laser", "map", 0.0, (0, 0, 0), q)
    with pytest.raises(TransformError, match="'odom' -> 'base_link' is both static and moving"):
        tree.add("odom", "base_link", 3.0, (0, 0, 0), q, static=True)
    with pytest.raises(TransformError, match="invalid rotation"):
        tree.add("laser", "cam", 0.0, (0, 0, 0), (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(TransformError, match="no transform from 'cam' to 'map'"):
        tree.lookup("map", "cam", 0.0)
