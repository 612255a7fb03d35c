"""Contours of B-spline surfaces with planes: marching squares on knot-aligned
grids (slice_grid, marching), exact crossing points, chord refinement to
1 um (chords), loops (loops)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from qr3d_slice.slicer.chords import chord_ok
from qr3d_slice.slicer.loops import order_loops, rings_to_polygons, signed_area
from qr3d_slice.slicer.marching import _TABLE, patch_contours
from qr3d_slice.slicer.slice_grid import make_grid, refine_side, slice_params
from support.solids import example, wave_five_patches


def test_marching_table_keeps_the_high_corners_on_the_left():
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    mids = 0.5 * (corners + np.roll(corners, -1, axis=0))     # edge k: corner k -> k+1
    for case in range(16):
        high = [(case >> k) & 1 for k in range(4)]
        n_seg = sum(1 for k in range(4) if high[k] and not high[(k + 1) % 4])
        for centre in (0, 1):
            segs = [tuple(s) for s in _TABLE[case, centre] if s[0] >= 0]
            assert len(segs) == n_seg
            for s, e in segs:
                assert high[s] and not high[(s + 1) % 4]       # leaves where high turns low
                assert not high[e] and high[(e + 1) % 4]
                d = mids[e] - mids[s]
                left = np.array([-d[1], d[0]])
                assert np.dot(corners[s] - mids[s], left) > 0   # the high corner s is on the left
            if n_seg == 2:                                       # a saddle
                joined = all((e - s) % 4 == 1 for s, e in segs)
                assert joined == bool(centre)


def test_order_loops_ranks_every_cycle():
    rng = np.random.default_rng(1)
    n = 1000
    perm = rng.permutation(n)
    cuts = np.sort(rng.choice(np.arange(1, n), 40, replace=False))
    succ = np.empty(n, dtype=np.int64)
    for cyc in np.split(perm, cuts):
        succ[cyc] = np.roll(cyc, -1)
    lab, rank = order_loops(succ)
    size = np.bincount(lab)
    assert len(size) == 41
    assert np.all(lab[succ] == lab)
    assert np.all(rank[succ] == (rank + 1) % size[lab])


def test_chord_test_on_circular_arcs():
    r, tol = 10.0, 1e-3
    for phi in np.linspace(0.005, 0.05, 40):          # central angle of the arc
        a = np.array([[r, 0.0]])
        b = np.array([[r * np.cos(phi), r * np.sin(phi)]])
        ta = np.array([[0.0, 1.0]])
        tb = np.array([[-np.sin(phi), np.cos(phi)]])
        sagitta = r * (1 - np.cos(phi / 2))
        ok = chord_ok(a, b, ta, tb, tol)[0]
        assert ok == (sagitta <= tol) or abs(sagitta - tol) < 0.02 * tol
    # a tangent that turns more than 60 degrees is never accepted
    assert not chord_ok(np.zeros((1, 2)), np.array([[0.1, 0]]), np.array([[0.0, 1.0]]),
                        np.array([[1.0, 0.0]]), 1e-3)[0]


def test_slice_params_are_knot_aligned_with_samples_in_every_span():
    s = wave_five_patches(qr=True, n_modules=5)[2]
    for d, knots in ((0, s.knots_u), (1, s.knots_v)):
        t = slice_params(s, d, 0.02, min_per_span=3)
        br = np.unique(knots[3:-3])
        assert set(br) <= set(t)
        per_span = np.diff(np.searchsorted(t, br))
        assert per_span.min() >= 3


def test_refined_side_is_within_the_chord_tolerance():
    surfs, _ = example("tablet")
    s = surfs["top"]
    t = refine_side(s, 0, np.linspace(0, 1, 5), 1e-3)
    p = s.evaluate(t, np.zeros_like(t))[:, :2]
    tm = np.linspace(0, 1, 20001)
    q = s.evaluate(tm, np.zeros_like(tm))[:, :2]
    import shapely
    line = shapely.LineString(p)
    assert shapely.distance(shapely.points(q), line).max() <= 1e-3


def test_crossings_are_exact_and_loops_oriented():
    surfs, _ = example("tablet")
    s = surfs["top"]
    g = make_grid(s, 0, (True,) * 4)
    hs = np.array([4.5, 5.5, 6.9])
    graph = patch_contours(g, hs)
    on = graph.kind == 0
    r = s.evaluate(graph.uv[on, 0], graph.uv[on, 1])
    assert np.abs(r[:, 2] - hs[graph.plane[on]]).max() <= 1e-11
    assert np.abs(r[:, :2] - graph.xyz[on, :2]).max() <= 1e-11
    assert np.all(graph.succ >= 0)          # one patch with walls: every piece closes
    lab, rank = order_loops(graph.succ)
    for k in np.unique(lab):
        m = lab == k
        ring = graph.xyz[m][np.argsort(rank[m]), :2]
        assert signed_area(ring) > 0        # around material: counter-clockwise


def test_rings_to_polygons_nests_holes_in_the_smallest_outer_loop():
    def sq(c, r, ccw=True):
        p = np.array([[c - r, c - r], [c + r, c - r], [c + r, c + r], [c - r, c + r]], float)
        return p if ccw else p[::-1]
    rings = [sq(0, 10), sq(0, 6, False), sq(0, 3), sq(0, 1, False), sq(20, 2)]
    mp = rings_to_polygons(rings)
    assert mp.is_valid and len(mp.geoms) == 3
    assert mp.area == pytest.approx(400 - 144 + 36 - 4 + 16)
    assert sorted(len(g.interiors) for g in mp.geoms) == [0, 1, 1]


def test_a_fold_of_no_width_is_no_hole():
    """Where a plane grazes a groove's rim the contour can close on itself in a
    fold: thousands of points, no area, no meaningful orientation.  It used to
    count as a hole outside every outer loop, and its self-intersection made the
    repair raise a GEOS TopologyException (the small batch part at 0.14 mm)."""
    import warnings
    t = np.linspace(0.0, 1.0, 2000)
    out_and_back = np.column_stack([5.0 + 0.02 * np.concatenate([t, t[::-1]]),
                                    0.3 + 1e-7 * np.sin(np.linspace(0, 40 * np.pi, 4000))])
    square = np.array([[-10, -10], [10, -10], [10, 10], [-10, 10]], float)
    hole = np.array([[-2, -2], [-2, 2], [2, 2], [2, -2]], float)       # clockwise
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mp = rings_to_polygons([square, hole, out_and_back, out_and_back[::-1] + [-10.0, 0.0]])
    assert mp.is_valid and mp.area == pytest.approx(400 - 16)


def test_a_self_intersecting_orphan_is_repaired_not_raised():
    """An invalid ring among orphan holes: the even-odd repair takes each ring's
    valid polygons (here a bow tie)."""
    from qr3d_slice.slicer.section import SectionWarning
    square = np.array([[-10, -10], [10, -10], [10, 10], [-10, 10]], float)
    orphan = np.array([[20, 20], [20, 22], [22, 22], [22, 20]], float)   # clockwise, outside
    eight = np.array([[3, 3], [5, 5], [5, 3], [3, 4]], float)          # its edges cross
    with pytest.warns(SectionWarning, match="outside every outer loop"):
        mp = rings_to_polygons([square, orphan, eight])
    assert mp.is_valid
    assert mp.area == pytest.approx(400 + 4 - shapely.make_valid(Polygon(eight)).area)
