"""Ordering, travels and retraction."""

import numpy as np
import pytest
from shapely.geometry import box

from qr3d_slice.slicer.layer import Feature, Road, Travel
from qr3d_slice.slicer.paths import order_paths, with_travels


def seg(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y1]], dtype=float)


def test_nearest_neighbour_order_and_reversal():
    paths = [seg(10, 0, 11, 0), seg(2, 0, 1, 0), seg(5, 0, 6, 0)]
    order, out, end, flipped = order_paths(paths, [False] * 3, (0, 0))
    assert order == [1, 2, 0] and flipped == [True, False, False]
    np.testing.assert_allclose(out[0], [[1, 0], [2, 0]])   # entered at its near end
    np.testing.assert_allclose(end, [11, 0])


def test_loop_is_rotated_to_nearest_vertex():
    sq = np.array([[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]], dtype=float)
    _, out, end, _ = order_paths([sq], [True], (5, 5))
    np.testing.assert_allclose(out[0][0], [4, 4])
    np.testing.assert_allclose(out[0][-1], [4, 4])
    assert len(out[0]) == 5


def test_order_is_a_permutation_for_many_paths():
    rng = np.random.default_rng(1)
    starts = rng.uniform(0, 50, (500, 2))
    paths = [np.stack([s, s + rng.uniform(-1, 1, 2)]) for s in starts]
    order, out, _, _ = order_paths(paths, [False] * 500, (0, 0))
    assert sorted(order) == list(range(500))
    hops = [np.hypot(*(b[0] - a[-1])) for a, b in zip(out, out[1:])]
    assert np.mean(hops) < 5.0                      # random order would be ~26 mm


def road(xy):
    return Road(np.asarray(xy, dtype=float), 0.4, 0.14, Feature.WALL_OUTER, 20.0)


def test_retract_only_over_open_space():
    region = box(0, 0, 10, 10).union(box(20, 0, 30, 10))
    roads = [road([[1, 1], [2, 1]]), road([[2.5, 1], [3, 1]]),     # 0.5 mm hop: no retract
             road([[8, 1], [9, 1]]),                               # 5 mm inside: no retract
             road([[21, 1], [22, 1]])]                             # across the gap: retract
    moves = with_travels(roads, region, (1, 1), retract_min=1.5, z_hop=0.3)
    travels = [m for m in moves if isinstance(m, Travel)]
    assert [t.retract for t in travels] == [False, False, True]
    assert [t.hop for t in travels] == [0.0, 0.0, 0.3]


def test_reversed_road_keeps_its_widths_with_its_segments():
    from qr3d_slice.slicer.paths import order_roads
    r = Road(np.array([[10.0, 0], [11, 0], [13, 0]]), 0.5, 0.14, Feature.GAP_FILL, 20.0,
             widths=np.array([0.3, 0.5]))
    (out,), end = order_roads([r], (20, 0))
    np.testing.assert_allclose(out.points[0], [13, 0])
    np.testing.assert_allclose(out.widths, [0.5, 0.3])
    assert out.volume == pytest.approx(r.volume)


def test_short_travel_over_a_groove_is_not_retracted():
    region = box(0, 0, 10, 10).difference(box(4, 4, 5, 5))
    roads = [road([[4, 3.5], [4.2, 4.5]]), road([[4.5, 5.5], [6, 6]])]
    moves = with_travels(roads, region, (4, 3.5), retract_min=1.5, z_hop=0.0)
    assert not any(m.retract for m in moves if isinstance(m, Travel))
