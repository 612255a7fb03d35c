"""Synthetic layer stacks and a rasteriser for the toolpath tests."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Point, box

from qr3d_slice.slicer.layer import Layer, Road, as_multipolygon
from qr3d_slice.slicer.planes import layer_planes

MODULE = 1.2


def stack(profile, height: float, region_at) -> list[Layer]:
    """Layers of a part ``height`` tall; ``region_at(z_mid)`` gives the region."""
    return [Layer(i, top, top - bot, as_multipolygon(region_at((bot + top) / 2)))
            for i, (bot, top) in enumerate(layer_planes(profile, height))]


def box_layers(profile, size=(20.0, 12.0), height=2.0, origin=(0.0, 0.0)) -> list[Layer]:
    x, y = origin
    reg = box(x, y, x + size[0], y + size[1])
    return stack(profile, height, lambda z: reg)


def cylinder_layers(profile, radius=8.0, height=2.0, centre=(0.0, 0.0)) -> list[Layer]:
    reg = Point(*centre).buffer(radius, quad_segs=64)
    return stack(profile, height, lambda z: reg)


def holed_plate(n: int = 6, m: float = MODULE, margin_modules: int = 1):
    """A square plate with an n x n grid of m x m holes at 2m pitch.

    Returns (region, holes, white_cells): the cells are the m x m modules
    that are not holes (the walls between grooves, the border)."""
    k = 2 * n - 1 + 2 * margin_modules          # modules across
    size = k * m
    plate = box(0, 0, size, size)
    holes, white = [], []
    for i in range(k):
        for j in range(k):
            cell = box(i * m, j * m, (i + 1) * m, (j + 1) * m)
            a, b = i - margin_modules, j - margin_modules
            is_hole = 0 <= a < 2 * n - 1 and 0 <= b < 2 * n - 1 and a % 2 == 0 and b % 2 == 0
            (holes if is_hole else white).append(cell)
    region = as_multipolygon(plate.difference(shapely.union_all(holes)))
    return region, holes, white


def random_modules(k: int = 15, margin_modules: int = 2, seed: int = 0, m: float = MODULE):
    """A QR-like plate: k x k random modules (half of them grooves) inside a
    white border.  Returns (region, holes, white_cells); diagonal contacts,
    isolated pillars, L-shapes and wide white areas all occur."""
    rng = np.random.default_rng(seed)
    black = rng.random((k, k)) < 0.5
    n = k + 2 * margin_modules
    holes, white = [], []
    for i in range(n):
        for j in range(n):
            cell = box(i * m, j * m, (i + 1) * m, (j + 1) * m)
            a, b = i - margin_modules, j - margin_modules
            is_hole = 0 <= a < k and 0 <= b < k and black[a, b]
            (holes if is_hole else white).append(cell)
    region = as_multipolygon(box(0, 0, n * m, n * m).difference(shapely.union_all(holes)))
    return region, holes, white


def grooved_layers(profile, region, *, base=1.4, depth=0.56):
    """A plate whose top ``depth`` is ``region`` (grooves) and solid below."""
    full = as_multipolygon(box(*region.bounds))
    return stack(profile, base + depth, lambda z: region if z > base else full)


def qr_part_layers(profile, *, n=5, base=1.4, depth=0.56):
    """A plate ``base + depth`` tall whose top ``depth`` has the holed grid
    (grooves); below it is solid.  Returns (layers, holes, white_cells)."""
    holed, holes, white = holed_plate(n)
    full = as_multipolygon(box(*holed.bounds))
    top = base + depth
    layers = stack(profile, top, lambda z: holed if z > base else full)
    return layers, holes, white


def road_area(roads: list[Road]):
    """The area the roads cover (each its own width; round caps and joins)."""
    geoms = []
    for r in roads:
        if r.widths is None:
            geoms.append(shapely.linestrings(r.points).buffer(r.width / 2, quad_segs=8))
        else:
            segs = shapely.linestrings(np.stack([r.points[:-1], r.points[1:]], axis=1))
            geoms.extend(shapely.buffer(segs, r.widths / 2, quad_segs=8))
    return shapely.union_all(geoms) if geoms else MultiPolygon()


def rasterise(area, bounds, pixel: float = 0.04):
    """(xs, ys, covered): pixel centres and whether ``area`` covers each."""
    x0, y0, x1, y1 = bounds
    xs = np.arange(x0 + pixel / 2, x1, pixel)
    ys = np.arange(y0 + pixel / 2, y1, pixel)
    gx, gy = np.meshgrid(xs, ys)
    shapely.prepare(area)
    cov = shapely.contains_xy(area, gx, gy)
    return gx, gy, cov


def cell_coverage(area, cell, pixel: float = 0.04) -> float:
    """Fraction of the pixels of ``cell`` covered by ``area``."""
    _, _, cov = rasterise(area, cell.bounds, pixel)
    return float(cov.mean())


def pixels_in(area, cell, shrink: float, pixel: float = 0.04) -> int:
    """Covered pixels inside ``cell`` eroded by ``shrink``."""
    inner = cell.buffer(-shrink, join_style="mitre")
    if inner.is_empty:
        return 0
    gx, gy, cov = rasterise(area, inner.bounds, pixel)
    shapely.prepare(inner)
    return int((cov & shapely.contains_xy(inner, gx, gy)).sum())
