"""Top / bottom skin: exactly where a layer is not covered above or below."""

import pytest
import shapely
from shapely.geometry import box

from qr3d_slice.slicer.layer import as_multipolygon
from qr3d_slice.slicer.skin import solid_areas

W = 0.4


def split(regions, top=2, bottom=2):
    regions = [as_multipolygon(r) for r in regions]
    return solid_areas(regions, regions, top_layers=top, bottom_layers=bottom, width=W)


def test_box_is_solid_top_and_bottom_only():
    out = split([box(0, 0, 10, 10)] * 8, top=3, bottom=2)
    solid = [s.area for s, _ in out]
    assert solid[:2] == pytest.approx([100.0] * 2)
    assert solid[2:5] == pytest.approx([0.0] * 3)
    assert solid[5:] == pytest.approx([100.0] * 3)
    for s, f in out:                               # a partition of the infill area
        assert s.area + f.area == pytest.approx(100.0)


def test_step_gets_top_skin_where_uncovered():
    big, small = box(0, 0, 20, 10), box(0, 0, 10, 10)
    out = split([big] * 4 + [small] * 4, top=2, bottom=2)
    solid, sparse = out[3]                         # last big layer, under the step
    assert solid.covers(box(10.5, 0.5, 19.5, 9.5))  # the uncovered half is solid
    assert sparse.area > 30                        # the covered half stays sparse
    s2, _ = out[1]
    assert s2.area == pytest.approx(200.0)         # bottom layers: all solid
    assert out[5][0].area == pytest.approx(0.0)    # covered above and below
    assert out[6][0].area == pytest.approx(100.0)  # the part's top 2 layers


def test_groove_floors_are_solid():
    plate = box(0, 0, 20, 20)
    grooves = shapely.union_all([box(2 + 4 * i, 2 + 4 * j, 4 + 4 * i, 4 + 4 * j)
                                 for i in range(4) for j in range(4)])
    grooved = plate.difference(grooves)
    regions = [plate] * 6 + [grooved] * 3
    out = split(regions, top=2, bottom=2)
    floor, _ = out[5]                              # right under the grooves
    assert floor.covers(grooves.buffer(-1e-6))
    deep, _ = out[3]                               # two layers further down: sparse
    assert deep.area == pytest.approx(0.0)


def test_no_skin_settings():
    out = split([box(0, 0, 5, 5)] * 3, top=0, bottom=0)
    assert all(s.is_empty for s, _ in out)


def test_one_layers_split_is_solid_areas_entry():
    """split_layer (one layer, from its own infill area: what a worker
    computes with the layer's walls) is exactly solid_areas' entry."""
    from qr3d_slice.slicer.skin import split_layer
    big, small = box(0, 0, 20, 10), box(0, 0, 10, 10)
    regions = [as_multipolygon(r) for r in [big] * 4 + [small] * 4]
    infill = [as_multipolygon(r.buffer(-0.8, join_style="mitre")) for r in regions]
    whole = solid_areas(regions, infill, top_layers=2, bottom_layers=2, width=W)
    wkb = [shapely.to_wkb(r) for r in regions]
    for i in range(len(regions)):
        one = split_layer(regions, wkb, i, infill[i], top_layers=2, bottom_layers=2, width=W)
        assert one[0].equals_exact(whole[i][0], 0.0) and one[1].equals_exact(whole[i][1], 0.0), i


def test_each_window_cover_is_computed_once():
    """With as many top as bottom layers, the window above layer i is the one
    below layer i + top + 1: the cache computes it once; a window all of
    layer i's own region, or beyond the part, is not computed at all."""
    from qr3d_slice.slicer import skin
    regions = [as_multipolygon(box(0, 0, 10 - 0.5 * (k % 3), 10)) for k in range(12)]
    infill = [as_multipolygon(r.buffer(-0.8, join_style="mitre")) for r in regions]
    wkb = [shapely.to_wkb(r) for r in regions]
    seen = []
    real = skin.window_cover

    def spy(regs, window):
        seen.append(window)
        return real(regs, window)

    skin.window_cover = spy
    try:
        covers: dict = {}
        got = [skin.split_layer(regions, wkb, i, infill[i], top_layers=3, bottom_layers=3,
                                width=W, covers=covers) for i in range(12)]
    finally:
        skin.window_cover = real
    assert len(seen) == len(set(seen)) == len(covers)
    assert all(0 <= lo and hi <= 12 for lo, hi in seen)
    assert len(seen) < 2 * 12 - 6
    for (lo, hi), cover in covers.items():
        assert cover.equals_exact(as_multipolygon(shapely.intersection_all(regions[lo:hi])), 0.0)
    fresh = [skin.split_layer(regions, wkb, i, infill[i], top_layers=3, bottom_layers=3, width=W)
             for i in range(12)]
    for (s1, f1), (s2, f2) in zip(got, fresh):
        assert s1.equals_exact(s2, 0.0) and f1.equals_exact(f2, 0.0)
