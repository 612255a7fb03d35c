"""Hatching: spacing, angles, clipping, density."""

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from qr3d_slice.slicer.infill import connect, hatch, hatch_paths, skin_lines, sparse_lines

W = 0.4


def lines_of(paths):
    """The hatch lines of zigzag polylines: their even segments (the odd
    ones are the connectors along the edge)."""
    if isinstance(paths, np.ndarray):
        return paths
    return np.concatenate([np.stack([p[:-1:2], p[1::2]], axis=1) for p in paths])


def angles(segs):
    segs = lines_of(segs)
    d = segs[:, 1] - segs[:, 0]
    return np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 180.0


def test_hatch_is_clipped_and_spaced():
    area = box(0, 0, 10, 10)
    segs = hatch(area, 1.0, 0.0)
    assert len(segs) == 11                       # y = 0, 1, ..., 10 (anchored at the origin)
    np.testing.assert_allclose(np.sort(segs[:, 0, 1]), np.arange(11.0))
    assert np.allclose(np.abs(segs[:, 1, 0] - segs[:, 0, 0]), 10.0)


def test_hatch_lines_stay_inside_and_split_at_holes():
    area = box(0, 0, 10, 10).difference(box(3, 3, 7, 7))
    segs = hatch(area, 0.5, 45.0)
    lines = shapely.linestrings(segs)
    assert shapely.covered_by(lines, area.buffer(1e-9)).all()
    assert not shapely.intersects(lines, box(3.01, 3.01, 6.99, 6.99)).any()
    np.testing.assert_allclose(angles(segs), 45.0, atol=1e-6)


def test_skin_alternates_45_and_minus_45():
    area = box(0, 0, 8, 8)
    np.testing.assert_allclose(angles(skin_lines(area, W, 0)), 45.0, atol=1e-6)
    np.testing.assert_allclose(angles(skin_lines(area, W, 1)), 135.0, atol=1e-6)


def test_skin_is_solid():
    area = box(0, 0, 8, 8)
    length = np.linalg.norm(np.diff(lines_of(skin_lines(area, W, 0)), axis=1), axis=2).sum()
    assert length * W == pytest.approx(area.area, rel=0.05)


def test_zigzag_connects_lines_along_the_edge():
    area = box(0, 0, 8, 8)
    paths = skin_lines(area, W, 0)
    assert len(paths) == 1                       # a square is one zigzag
    p = paths[0]
    conn = np.stack([p[1:-1:2], p[2::2]], axis=1)
    assert np.hypot(*(conn[:, 1] - conn[:, 0]).T).max() <= W * np.sqrt(2) + 1e-6
    on_edge = shapely.distance(shapely.linestrings(conn), area.exterior)
    assert np.allclose(on_edge, 0.0, atol=1e-9)


def test_zigzag_does_not_jump_across_a_hole():
    area = box(0, 0, 10, 10).difference(box(2, 2, 8, 8))
    paths = hatch_paths(area, 0.5, 0.0)
    for p in paths:
        assert shapely.covered_by(shapely.linestrings(p), area.buffer(1e-6))
    seg, idx = hatch(area, 0.5, 0.0, return_lines=True)
    assert len(connect(seg, idx, area, max_gap=0.0)) == len(seg)


@pytest.mark.parametrize("pattern", ["rectilinear", "grid"])
@pytest.mark.parametrize("density", [0.2, 0.5])
def test_sparse_density(pattern, density):
    area = Point(0, 0).buffer(10, quad_segs=32)
    segs = lines_of(sparse_lines(area, W, density, pattern, 45.0, 3))
    length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1).sum()
    assert length * W / area.area == pytest.approx(density, rel=0.06)
    a = np.unique(np.round(angles(segs)))
    assert len(a) == (2 if pattern == "grid" else 1)


def test_sparse_rectilinear_turns_each_layer():
    area = box(0, 0, 10, 10)
    a0 = angles(sparse_lines(area, W, 0.2, "rectilinear", 45.0, 0))
    a1 = angles(sparse_lines(area, W, 0.2, "rectilinear", 45.0, 1))
    np.testing.assert_allclose(a0, 45.0, atol=1e-6)
    np.testing.assert_allclose(a1, 135.0, atol=1e-6)


def test_empty_area():
    assert hatch(box(0, 0, 0, 0), 1.0, 0.0).shape == (0, 2, 2)
