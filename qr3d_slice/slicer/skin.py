"""Top / bottom solid skin: where a layer's infill area is not covered.

A point of layer i's infill area is *solid* when one of the ``top_layers``
layers above it, or one of the ``bottom_layers`` layers below it, has no
part there (beyond the part's top or bottom counts as no part).  So the
first and last few layers are solid, and so is every floor of a QR groove:
the layers just below a groove bottom are not covered by the grooved
layers above them.

The solid area is grown by one road width into the infill area (the skin
edge anchors on the sparse infill, a groove floor is solid to its walls),
and sparse pieces too thin to hatch (narrower than ``MIN_SPARSE`` road
widths) join the skin.
"""

from __future__ import annotations

from collections.abc import Sequence

import shapely
from shapely.geometry import MultiPolygon

from .layer import as_multipolygon
from .perimeters import opening

MIN_SPARSE = 2.0    # x road width
EXPAND = 1.0        # x road width the solid area grows into the infill area


def _covered(regions: Sequence[MultiPolygon], wkb: Sequence[bytes], i: int,
             lo: int, hi: int) -> MultiPolygon | None:
    """The intersection of regions[lo:hi] (None = all identical to layer i,
    so it covers layer i exactly); an empty MultiPolygon when the window
    leaves the part."""
    if lo < 0 or hi > len(regions):
        return MultiPolygon()
    window = range(lo, hi)
    if all(wkb[j] == wkb[i] for j in window):
        return None
    return as_multipolygon(shapely.intersection_all([regions[j] for j in window]))


def solid_areas(regions: Sequence[MultiPolygon], infill_areas: Sequence[MultiPolygon | None], *,
                top_layers: int, bottom_layers: int, width: float,
                only: Sequence[int] | None = None) -> list[tuple[MultiPolygon, MultiPolygon] | None]:
    """(solid, sparse) areas of each layer: a partition of its infill area.
    ``only``: the layers wanted (the others' infill areas may be None, and
    their entries are None)."""
    regions = [as_multipolygon(r) for r in regions]
    wkb = [shapely.to_wkb(r) for r in regions]
    out: list[tuple[MultiPolygon, MultiPolygon] | None] = [None] * len(infill_areas)
    for i in (range(len(infill_areas)) if only is None else only):
        out[i] = _split(regions, wkb, i, as_multipolygon(infill_areas[i]), top_layers=top_layers,
                        bottom_layers=bottom_layers, width=width)
    return out


def _split(regions, wkb, i: int, area: MultiPolygon, *, top_layers: int, bottom_layers: int,
           width: float) -> tuple[MultiPolygon, MultiPolygon]:
    """Layer i's (solid, sparse)."""
    if area.is_empty:
        return (MultiPolygon(), MultiPolygon())
    uncovered = []
    if top_layers > 0:
        above = _covered(regions, wkb, i, i + 1, i + 1 + top_layers)
        if above is not None:
            uncovered.append(area.difference(above))
    if bottom_layers > 0:
        below = _covered(regions, wkb, i, i - bottom_layers, i)
        if below is not None:
            uncovered.append(area.difference(below))
    solid = as_multipolygon(shapely.union_all(uncovered)) if uncovered else MultiPolygon()
    if solid.is_empty:
        return (MultiPolygon(), area)
    solid = as_multipolygon(solid.buffer(EXPAND * width, join_style="mitre").intersection(area))
    sparse = as_multipolygon(opening(area.difference(solid), MIN_SPARSE * width / 2))
    solid = as_multipolygon(area.difference(sparse))
    return (solid, sparse)
