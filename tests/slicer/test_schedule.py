"""The layers' work over the pool: costliest first, results in order, and
the plan of a layer the same however its work is split."""

import numpy as np
import shapely
from shapely.geometry import Point, box

from qr3d_slice import parallel
from qr3d_slice.slicer.layer import as_multipolygon
from qr3d_slice.slicer.toolpaths import _region_perimeters, plan_layer


def _cube(x):
    return x ** 3


def test_costliest_first_is_a_stable_falling_order():
    cost = [1, 5, 3, 5, 0, 3]
    order = parallel.costliest_first(cost)
    assert sorted(order) == list(range(len(cost)))
    assert [cost[i] for i in order] == sorted(cost, reverse=True)
    assert order == [1, 3, 2, 5, 0, 4]                  # ties keep their order


def test_a_costed_map_keeps_the_items_order():
    items = list(range(30))
    cost = [(7 * x) % 11 for x in items]
    assert parallel.map_in_order(_cube, items, jobs=2, cost=cost) == [x ** 3 for x in items]
    assert parallel.map_in_order(_cube, items, jobs=1, cost=cost) == [x ** 3 for x in items]


def test_a_layers_plan_is_the_same_with_its_walls_given(profile):
    """plan_layer finds the walls itself, or takes them (a memo's): the same
    groups, point for point; its cost is the points it hands to ordering."""
    w = profile.process.road_width_mm
    region = as_multipolygon(box(0, 0, 20, 12).difference(Point(6, 6).buffer(2))
                             .union(box(30, 0, 36, 5)))
    split = (as_multipolygon(box(0, 0, 20, 6)).intersection(region), as_multipolygon(box(0, 6, 40, 12))
             .intersection(region))
    per = _region_perimeters(region, width=w, count=profile.process.perimeters)
    a = plan_layer(region, None, split, profile=profile, number=3)
    b = plan_layer(region, per, lambda infill: split, profile=profile, number=3)
    assert len(a.groups) == len(b.groups) == 2
    for ga, gb in zip(a.groups, b.groups):
        assert [g[0] for g in ga] == [g[0] for g in gb]
        for (_, pa, _, ca, sa), (_, pb, _, cb, sb) in zip(ga, gb):
            assert (ca, sa) == (cb, sb) and len(pa) == len(pb)
            assert all(np.array_equal(x, y) for x, y in zip(pa, pb))
    assert a.comb.equals_exact(b.comb, 0.0)
    assert a.cost() == sum(len(xy) for isl in a.groups for g in isl for xy in g[1]) > 0
    assert shapely.equals_exact(a.perims[0].infill_area, per[0].infill_area, 0.0)


def test_as_done_yields_every_result_once():
    """as_done: each (index, result) once, in any order over the pool, in
    the given order where serial; a consumer can stop early."""
    items = list(range(20))
    order = parallel.costliest_first([(5 * x) % 7 for x in items])
    for jobs in (1, 2):
        got = list(parallel.as_done(_cube, items, jobs=jobs, order=order))
        assert sorted(got) == [(x, x ** 3) for x in items]
        if jobs == 1:
            assert [i for i, _ in got] == order
    first = next(parallel.as_done(_cube, items, jobs=2))
    assert first[1] == first[0] ** 3
