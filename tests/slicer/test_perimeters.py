"""Walls and gap fill: counts, positions, and the QR grooves surviving."""

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon, box

from qr3d_slice.slicer.layer import Feature, Road
from qr3d_slice.slicer.perimeters import generate_perimeters, medial_axis
from support.synthetic_parts import cell_coverage, holed_plate, pixels_in, road_area

W = 0.4


def roads_of(per, w=W):
    out = [Road(loop, w, 0.14, Feature.WALL_OUTER, 20.0, True) for d in per.walls for loop in d]
    out += [Road(xy, wd.max(), 0.14, Feature.GAP_FILL, 20.0, widths=wd) for xy, wd in per.gap_fill]
    return out


def test_box_walls_are_insets_of_the_edge():
    per = generate_perimeters(box(0, 0, 10, 8), W, 3)
    assert [len(d) for d in per.walls] == [1, 1, 1]
    for depth, (loop,) in enumerate(per.walls):
        d = W / 2 + depth * W
        np.testing.assert_allclose(shapely.linestrings(loop).bounds, (d, d, 10 - d, 8 - d), atol=1e-9)
        np.testing.assert_allclose(loop[0], loop[-1])
    # the infill area starts at the inner edge of the innermost wall
    np.testing.assert_allclose(per.infill_area.bounds, (1.2, 1.2, 8.8, 6.8), atol=1e-9)
    assert per.gap_fill == ()


def test_hole_gets_its_own_walls_and_stays_open():
    region = box(0, 0, 10, 10).difference(box(4, 4, 6, 6))
    per = generate_perimeters(region, W, 2)
    assert [len(d) for d in per.walls] == [2, 2]      # outline + hole, twice
    area = road_area(roads_of(per))
    assert area.intersection(box(4, 4, 6, 6)).area < 1e-9


def test_zero_perimeters_leaves_everything_to_infill():
    per = generate_perimeters(box(0, 0, 5, 5), W, 0)
    assert per.walls == () and per.infill_area.area == pytest.approx(25.0)


@pytest.mark.parametrize("width", [0.3, 0.25])
def test_thin_ridge_is_one_road_inside_it(width):
    ridge = box(0, 0, 10, width)
    per = generate_perimeters(ridge, W, 2)
    assert per.walls == ()
    area = road_area(roads_of(per))
    assert area.difference(ridge).area < 0.01 * ridge.area     # within a small tolerance
    assert area.intersection(ridge).area > 0.9 * ridge.area
    for xy, wd in per.gap_fill:
        assert len(wd) == len(xy) - 1
        assert (0.6 * W - 1e-9 <= wd).all() and (wd <= width + 0.006).all()


def test_sliver_narrower_than_0_6_road_is_not_printed():
    per = generate_perimeters(box(0, 0, 10, 0.2), W, 2)
    assert per.walls == () and per.gap_fill == ()


def test_1_2_mm_wall_is_three_roads():
    strip = box(0, 0, 12, 1.2)
    per = generate_perimeters(strip, W, 2)
    assert [len(d) for d in per.walls] == [1]        # the second wall cannot fit ...
    assert per.gap_fill                              # ... the middle road is gap fill
    segs = [(a, b) for xy, wd in per.gap_fill for a, b, s in zip(xy, xy[1:], wd)
            if abs(s - W) < 1e-9]
    assert sum(np.hypot(*(b - a)) for a, b in segs) > 10.0
    assert all(abs(a[1] - 0.6) < 1e-6 and abs(b[1] - 0.6) < 1e-6 for a, b in segs)
    # the straight middle road is one segment, not one per Voronoi edge
    assert max(np.hypot(*(b - a)) for a, b in segs) > 10.0
    area = road_area(roads_of(per))
    assert area.intersection(strip).area > 0.98 * strip.area
    assert area.difference(strip).area < 1e-6


def test_isolated_pillar_is_covered():
    pillar = box(0, 0, 1.2, 1.2)
    per = generate_perimeters(pillar, W, 2)
    area = road_area(roads_of(per))
    assert cell_coverage(area, pillar) >= 0.9
    assert area.difference(pillar).area < 1e-6


def test_holed_plate_grooves_open_and_walls_covered():
    region, holes, white = holed_plate(6)
    per = generate_perimeters(region, W, 2)
    area = road_area(roads_of(per))
    # no road enters a groove (tolerance 0.02 mm at its edge)
    assert all(pixels_in(area, h, 0.02) == 0 for h in holes)
    assert area.difference(region.buffer(0.005)).area < 1e-6
    # every white module (the 1.2 mm walls between grooves, the border) is printed
    cover = np.array([cell_coverage(area, c) for c in white])
    assert cover.min() >= 0.9, f"worst white cell {cover.min():.3f}"


def random_star(rng, r_min, r_max) -> Polygon:
    """A random star-shaped polygon of 5-11 vertices around the origin."""
    n = rng.integers(5, 12)
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = rng.uniform(r_min, r_max, n)
    return Polygon(np.stack([r * np.cos(t), r * np.sin(t)], axis=1)).buffer(0)


def test_opening_never_adds_area():
    """A mitred dilation grows spikes past acute corners that the erosion
    made; the opening is clipped to the shape (random polygons: about a
    quarter of them grow a spike without the clip)."""
    from qr3d_slice.slicer.perimeters import opening
    rng = np.random.default_rng(0)
    for _ in range(40):
        g = random_star(rng, 1, 6)
        assert opening(g, 0.8).difference(g).area < 1e-9


def test_random_polygons_infill_area_and_roads_inside():
    rng = np.random.default_rng(0)
    for _ in range(30):
        g = random_star(rng, 2, 8)
        per = generate_perimeters(g, W, 1)
        assert per.infill_area.difference(g).area < 1e-9
        assert road_area(roads_of(per)).difference(g.buffer(0.01)).area < 1e-6


@pytest.mark.parametrize("points", [5, 7])
def test_star_roads_stay_inside(points):
    """Acute corners: walls, gap fill and the infill area stay in the region."""
    t = np.linspace(0, 2 * np.pi, 2 * points, endpoint=False)
    r = np.where(np.arange(2 * points) % 2 == 0, 8.0, 2.5)
    star = Polygon(np.stack([r * np.cos(t), r * np.sin(t)], axis=1))
    per = generate_perimeters(star, W, 2)
    area = road_area(roads_of(per))
    assert area.difference(star.buffer(0.01)).area < 1e-6
    assert per.infill_area.difference(star).area < 1e-12


def test_medial_axis_of_a_rectangle_is_its_centreline():
    lines = medial_axis(box(0, 0, 10, 0.4), 0.24, 0.08)
    longest = max(lines, key=len)
    assert np.allclose(longest[:, 1], 0.2, atol=1e-6)
    assert np.ptp(longest[:, 0]) > 9.5


def test_circle_walls_follow_the_edge():
    disc = Point(0, 0).buffer(5, quad_segs=64)
    per = generate_perimeters(disc, W, 2)
    r = np.hypot(*per.walls[0][0].T)
    assert np.allclose(r, 5 - W / 2, atol=0.01)


def test_polygon_parts_are_as_multipolygons_parts():
    """polygon_parts / multipolygon (vectorised) give disjoint_union what the
    polygons of as_multipolygon of each geometry give, in order."""
    import numpy as np
    import shapely
    from shapely.geometry import GeometryCollection, LineString, MultiPolygon, Polygon

    from qr3d_slice.slicer.layer import as_multipolygon
    from qr3d_slice.slicer.perimeters import disjoint_union, multipolygon, polygon_parts
    a, b, c = box(0, 0, 1, 1), box(2, 0, 3, 1), box(4, 0, 5, 1).difference(box(4.2, 0.2, 4.8, 0.8))
    cases = [[a, MultiPolygon([b, c])], [MultiPolygon(), a, Polygon(), None, b],
             [GeometryCollection([a, LineString([(0, 0), (1, 1)])]), c], []]
    for geoms in cases:
        want = [p for g in geoms for p in as_multipolygon(g).geoms]
        got = polygon_parts(geoms)
        assert len(got) == len(want) and all(x.equals_exact(y, 0.0) for x, y in zip(got, want))
        assert disjoint_union(geoms).equals_exact(MultiPolygon(want) if want else MultiPolygon(), 0.0)
    assert multipolygon(np.empty(0, dtype=object)).is_empty
    assert shapely.get_num_geometries(multipolygon(polygon_parts([a, b]))) == 2
