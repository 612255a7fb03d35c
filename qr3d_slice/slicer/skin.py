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


def _needs_cover(wkb: Sequence[bytes], i: int, lo: int, hi: int) -> bool:
    """Whether layer i needs the intersection of regions[lo:hi]: not when the
    window leaves the part (nothing covers), nor when it is all layer i."""
    return 0 <= lo and hi <= len(wkb) and any(wkb[j] != wkb[i] for j in range(lo, hi))


def window_cover(regions: Sequence[MultiPolygon], window: tuple[int, int]) -> MultiPolygon:
    """The intersection of regions[lo:hi]."""
    lo, hi = window
    return as_multipolygon(shapely.intersection_all([regions[j] for j in range(lo, hi)]))


def _covered(regions: Sequence[MultiPolygon], wkb: Sequence[bytes], i: int,
             lo: int, hi: int, covers=None) -> MultiPolygon | None:
    """The intersection of regions[lo:hi] (None = all identical to layer i,
    so it covers layer i exactly); an empty MultiPolygon when the window
    leaves the part.  ``covers``: a cache of ``window_cover`` by window
    (filled here; with as many top as bottom layers, each is used twice)."""
    if lo < 0 or hi > len(regions):
        return MultiPolygon()
    if not _needs_cover(wkb, i, lo, hi):
        return None
    if covers is None:
        return window_cover(regions, (lo, hi))
    if (lo, hi) not in covers:      # the window above layer i is below layer i + top + 1
        covers[(lo, hi)] = window_cover(regions, (lo, hi))
    return covers[(lo, hi)]


def solid_areas(regions: Sequence[MultiPolygon], infill_areas: Sequence[MultiPolygon], *,
                top_layers: int, bottom_layers: int, width: float
                ) -> list[tuple[MultiPolygon, MultiPolygon]]:
    """(solid, sparse) areas of each layer: a partition of its infill area
    (the whole part at once; the toolpaths split each layer in its own task,
    ``split_layer``)."""
    regions = [as_multipolygon(r) for r in regions]
    wkb = [shapely.to_wkb(r) for r in regions]
    covers: dict = {}
    return [split_layer(regions, wkb, i, area, top_layers=top_layers, bottom_layers=bottom_layers,
                        width=width, covers=covers) for i, area in enumerate(infill_areas)]


def split_layer(regions: Sequence[MultiPolygon], wkb: Sequence[bytes], i: int, area, *,
                top_layers: int, bottom_layers: int, width: float, covers=None
                ) -> tuple[MultiPolygon, MultiPolygon]:
    """Layer i's (solid, sparse): ``solid_areas`` for one layer, which needs
    only its own infill area (so each layer's can be found with its walls,
    in a worker).  ``regions``: MultiPolygons; ``wkb``: theirs; ``covers``:
    a cache of window covers (see ``_covered``)."""
    area = as_multipolygon(area)
    if area.is_empty:
        return (MultiPolygon(), MultiPolygon())
    uncovered = []
    if top_layers > 0:
        above = _covered(regions, wkb, i, i + 1, i + 1 + top_layers, covers)
        if above is not None:
            uncovered.append(area.difference(above))
    if bottom_layers > 0:
        below = _covered(regions, wkb, i, i - bottom_layers, i, covers)
        if below is not None:
            uncovered.append(area.difference(below))
    solid = as_multipolygon(shapely.union_all(uncovered)) if uncovered else MultiPolygon()
    if solid.is_empty:
        return (MultiPolygon(), area)
    solid = as_multipolygon(solid.buffer(EXPAND * width, join_style="mitre").intersection(area))
    sparse = as_multipolygon(opening(area.difference(solid), MIN_SPARSE * width / 2))
    solid = as_multipolygon(area.difference(sparse))
    return (solid, sparse)
