"""Whole toolpath plans on synthetic parts."""

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from qr3d_slice.errors import QR3DError
from qr3d_slice.slicer.layer import Feature, Layer, as_multipolygon
from qr3d_slice.slicer.toolpaths import build_toolpaths
from support.synthetic_parts import (box_layers, cell_coverage, cylinder_layers, grooved_layers,
                             pixels_in, qr_part_layers, random_modules, road_area, stack)


@pytest.fixture(scope="module")
def box_plan(profile):
    layers = box_layers(profile, (20.0, 12.0), 2.0)
    return layers, build_toolpaths(layers, profile)


@pytest.fixture(scope="module")
def qr_plan(profile):
    layers, holes, white = qr_part_layers(profile, n=4)
    return layers, holes, white, build_toolpaths(layers, profile)


def features(lt):
    return [r.feature for r in lt.roads]


def test_box_walls_skin_and_fill(profile, box_plan):
    layers, plan = box_plan
    p = profile.process
    part = plan.part_layers
    assert len(part) == len(layers)
    assert len(plan.layers) == len(layers) + p.raft_layers
    n = len(part)
    for i, lt in enumerate(part):
        f = features(lt)
        assert f.count(Feature.WALL_OUTER) == 1
        assert f.count(Feature.WALL_INNER) == p.perimeters - 1
        solid = i < p.bottom_layers or i >= n - p.top_layers
        assert (Feature.SKIN in f) == solid, i
        assert (Feature.FILL in f) == (not solid), i
    # walls first, outer before inner, then infill
    f = features(part[5])
    assert f.index(Feature.WALL_OUTER) < f.index(Feature.WALL_INNER) < f.index(Feature.FILL)


def test_roads_have_layer_height_and_first_layer_speed(profile, box_plan):
    layers, plan = box_plan
    p = profile.process
    part = plan.part_layers
    assert all(r.speed == p.first_layer_speed_mm_s for r in part[0].roads)
    assert {r.speed for r in part[5].roads if r.feature is Feature.WALL_OUTER} == {
        p.outer_perimeter_speed_mm_s}
    assert {r.speed for r in part[5].roads if r.feature is Feature.FILL} == {p.infill_speed_mm_s}
    for layer, lt in zip(layers, part):
        assert lt.z == layer.z
        assert all(r.height == layer.height for r in lt.roads)


def test_raft_is_below_the_part(profile, box_plan):
    _, plan = box_plan
    raft = [lt for lt in plan.layers if lt.is_raft]
    assert len(raft) == profile.process.raft_layers
    assert all(lt.z < 0 for lt in raft)
    assert plan.raft_height == pytest.approx(3 * 0.25 + 0.15)
    assert raft[0].z - raft[0].height == pytest.approx(-plan.raft_height)


def test_every_road_inside_its_layer(profile, qr_plan):
    layers, _, _, plan = qr_plan
    for layer, lt in zip(layers, plan.part_layers):
        area = road_area(lt.roads)
        assert area.difference(layer.region.buffer(0.01)).area < 1e-3, layer.index


def test_qr_grooves_stay_open_and_walls_are_printed(profile, qr_plan):
    layers, holes, white, plan = qr_plan
    grooved = [lt for layer, lt in zip(layers, plan.part_layers)
               if layer.region.area < box(*layer.region.bounds).area - 1]
    assert len(grooved) == 4                              # 0.56 mm of 0.14 mm layers
    for lt in grooved:
        area = road_area(lt.roads)
        assert all(pixels_in(area, h, 0.02) == 0 for h in holes), lt.number
        cover = np.array([cell_coverage(area, c) for c in white])
        assert cover.min() >= 0.9, (lt.number, cover.min())


@pytest.mark.parametrize("seed", [0, 1])
def test_random_qr_pattern_survives(profile, seed):
    region, holes, white = random_modules(13, seed=seed)
    layers = grooved_layers(profile, region)
    plan = build_toolpaths(layers, profile)
    lt = next(lt for layer, lt in zip(layers, plan.part_layers) if layer.region is region)
    area = road_area(lt.roads)
    assert area.difference(region.buffer(0.01)).area < 1e-3
    assert all(pixels_in(area, h, 0.02) == 0 for h in holes)
    cover = np.array([cell_coverage(area, c) for c in white])
    assert cover.min() >= 0.9, cover.min()


def test_irregular_stack_roads_stay_inside(profile):
    """Blobs that change from layer to layer (skin everywhere, acute corners,
    narrow parts): no road leaves its layer."""
    from shapely.geometry import Polygon
    rng = np.random.default_rng(3)
    t = np.linspace(0, 2 * np.pi, 9, endpoint=False)
    base = rng.uniform(4, 10, 9)
    holes = shapely.union_all([box(x, y, x + 1.2, y + 1.2)
                               for x, y in rng.uniform(-5, 4, (12, 2))])

    def region_at(z):
        r = base * (1 + 0.08 * np.sin(3 * z + np.arange(9)))
        blob = Polygon(np.stack([r * np.cos(t), r * np.sin(t)], axis=1))
        return blob.difference(holes) if z > 1.0 else blob

    layers = stack(profile, 1.5, region_at)
    plan = build_toolpaths(layers, profile)
    for layer, lt in zip(layers, plan.part_layers):
        area = road_area(lt.roads)
        assert area.difference(layer.region.buffer(0.01)).area < 1e-4, lt.number


def test_groove_floors_are_solid_skin(profile, qr_plan):
    layers, holes, _, plan = qr_plan
    first_grooved = next(i for i, l in enumerate(layers)
                         if l.region.area < box(*l.region.bounds).area - 1)
    floor = plan.part_layers[first_grooved - 1]
    skin = road_area([r for r in floor.roads if r.feature is Feature.SKIN])
    for h in holes:
        assert cell_coverage(skin, h) > 0.95


def test_cylinder_plan(profile):
    layers = cylinder_layers(profile, 6.0, 1.0)
    plan = build_toolpaths(layers, profile)
    for lt in plan.part_layers:
        outer = [r for r in lt.roads if r.feature is Feature.WALL_OUTER]
        assert len(outer) == 1
        assert np.allclose(np.hypot(*outer[0].points.T), 6.0 - 0.2, atol=0.01)


def test_islands_are_joined_by_retracted_travels(profile):
    a, b = box(0, 0, 6, 6), box(16, 0, 22, 6)
    layers = stack(profile, 0.6, lambda z: a.union(b))
    plan = build_toolpaths(layers, profile)
    for lt in plan.part_layers:
        long = [t for t in lt.travels if t.length > 8.0]
        assert long and all(t.retract for t in long)
        inside = [t for t in lt.travels if t.length < 1.0]
        assert not any(t.retract for t in inside)
        # nearest-neighbour: one island, then the other (one long hop)
        hops = [t for t in lt.travels if min(t.start[0], t.end[0]) < 8 < max(t.start[0], t.end[0])]
        assert len(hops) <= 2


def test_no_raft_has_a_skirt(profile_no_raft):
    layers = box_layers(profile_no_raft, (10.0, 10.0), 0.6)
    plan = build_toolpaths(layers, profile_no_raft)
    assert plan.raft_height == 0.0 and not any(lt.is_raft for lt in plan.layers)
    first = plan.layers[0]
    assert first.roads[0].feature is Feature.SKIRT
    assert not any(r.feature is Feature.SKIRT for r in plan.layers[1].roads)


def test_bad_layers(profile):
    with pytest.raises(QR3DError):
        build_toolpaths([], profile)
    r = as_multipolygon(box(0, 0, 1, 1))
    with pytest.raises(QR3DError):
        build_toolpaths([Layer(0, 0.2, 0.2, r), Layer(1, 0.2, 0.14, r)], profile)
