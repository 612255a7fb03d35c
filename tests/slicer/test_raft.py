"""The raft: footprint, layers, heights, density."""

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from qr3d_slice.slicer.layer import Feature
from qr3d_slice.slicer.raft import build_raft, build_skirt, footprint, raft_height
from support.synthetic_parts import holed_plate


def test_raft_layers_and_heights(profile):
    p = profile.process
    layers = build_raft(box(0, 0, 10, 10), profile)
    assert len(layers) == p.raft_layers
    assert [l.number for l in layers] == list(range(-p.raft_layers, 0))
    top = raft_height(profile)
    assert top == pytest.approx(p.raft_layers * p.raft_layer_height_mm + p.raft_gap_mm)
    for k, l in enumerate(layers):
        assert l.z == pytest.approx((k + 1) * p.raft_layer_height_mm - top)
        assert l.height == pytest.approx(p.raft_layer_height_mm)
        assert all(r.feature is Feature.SUPPORT for r in l.roads)
    # the part's bottom (z = 0) is raft_gap above the raft's top
    assert -layers[-1].z == pytest.approx(p.raft_gap_mm)


def test_raft_covers_the_grown_footprint(profile):
    region, _, _ = holed_plate(3)
    layers = build_raft(region, profile)
    fp = footprint(region, profile.process.raft_margin_mm)
    assert fp.area == pytest.approx(box(*region.bounds).buffer(3.0).area, rel=0.01)
    x0, y0, x1, y1 = region.bounds
    for l in layers:
        pts = np.concatenate([r.points for r in l.roads])
        assert pts[:, 0].min() < x0 - 2.5 and pts[:, 0].max() > x1 + 2.5
        assert shapely.covered_by(shapely.points(pts), fp.buffer(1e-6)).all()
    base, top = layers[0], layers[-1]
    base_len = sum(r.length * r.width for r in base.roads)
    top_len = sum(r.length * r.width for r in top.roads)
    assert base_len < 0.75 * fp.area           # the base is sparse
    assert top_len > 0.85 * fp.area            # the top is dense
    assert max(r.width for r in base.roads) > profile.process.road_width_mm


def test_no_raft(profile_no_raft, profile):
    assert build_raft(box(0, 0, 5, 5), profile_no_raft) == []
    assert raft_height(profile_no_raft) == 0.0
    skirt = build_skirt(box(0, 0, 5, 5), profile_no_raft, 0.2)
    assert len(skirt) == 1 and skirt[0].feature is Feature.SKIRT
    assert build_skirt(box(0, 0, 5, 5), profile, 0.2) == []
