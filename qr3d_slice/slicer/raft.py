"""The raft Z-Suite prints under ABS parts, and the skirt when there is none.

The raft covers the first layer's footprint (holes filled) grown by
``process.raft_margin_mm``.  It has ``process.raft_layers`` layers of
``process.raft_layer_height_mm``:

* the base: wide roads (``BASE_WIDTH`` x road width) at ``BASE_SPACING``
  of their width, sparse, inside one loop around the footprint -- thick
  enough to flatten onto the bed;
* the interface: 100 % dense roads of road width, turning 90 degrees each
  layer; the top one runs at -45 degrees, across the part's first skin.

The part starts ``process.raft_gap_mm`` above the raft's top (an air gap
that lets the raft peel off), so in the stack frame (part bottom at 0)
raft layer k has its top at ``(k + 1) * h_raft - raft_height`` (plus the
part's bottom z0 when that is not 0) where
``raft_height = raft_layers * h_raft + raft_gap``.
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely.geometry import MultiPolygon, Polygon

from .infill import hatch_paths
from .layer import Feature, Road, as_multipolygon
from .perimeters import MITRE, loops_of

BASE_WIDTH = 2.0      # x road width
BASE_SPACING = 2.0    # x base road width between base roads
SKIRT_DISTANCE = 3.0  # mm from the first layer's footprint
SIMPLIFY = 0.01       # mm


@dataclass(frozen=True, eq=False)
class RaftLayer:
    number: int        # Cura layer number: -raft_layers .. -1
    z: float           # top of the layer, stack frame (negative)
    height: float
    roads: tuple[Road, ...]
    footprint: MultiPolygon


def footprint(region, margin: float) -> MultiPolygon:
    """The region's outline with holes filled, grown by ``margin``."""
    region = as_multipolygon(region)
    if region.is_empty:
        return MultiPolygon()
    filled = shapely.union_all([Polygon(p.exterior) for p in region.geoms])
    grown = filled.buffer(margin, quad_segs=8) if margin > 0 else filled
    grown = shapely.simplify(grown, SIMPLIFY, preserve_topology=True)
    return as_multipolygon(shapely.union_all([Polygon(p.exterior) for p in as_multipolygon(grown).geoms]))


def raft_height(profile) -> float:
    """Raft top + air gap: where the part's bottom is above the bed (0 without raft)."""
    p = profile.process
    if not p.raft:
        return 0.0
    return p.raft_layers * p.raft_layer_height_mm + p.raft_gap_mm


def build_raft(first_region, profile, z0: float = 0.0) -> list[RaftLayer]:
    """The raft layers under ``first_region`` (the part's first layer, whose
    bottom is at ``z0``), or []."""
    p = profile.process
    if not p.raft:
        return []
    w = p.road_width_mm
    h = p.raft_layer_height_mm
    top = raft_height(profile)
    area = footprint(first_region, p.raft_margin_mm)
    if area.is_empty:
        return []
    layers: list[RaftLayer] = []
    for k in range(p.raft_layers):
        z = z0 + (k + 1) * h - top
        roads: list[Road] = []
        if k == 0 and p.raft_layers > 1:
            wb = BASE_WIDTH * w
            speed = p.first_layer_speed_mm_s
            centre = as_multipolygon(area.buffer(-wb / 2, **MITRE))
            roads += [Road(loop, wb, h, Feature.SUPPORT, speed, closed=True)
                      for loop in loops_of(centre)]
            inner = as_multipolygon(centre.buffer(-wb / 2, **MITRE))
            segs = hatch_paths(inner, BASE_SPACING * wb, 0.0, min_length=wb)
        else:
            wk = w
            speed = p.first_layer_speed_mm_s if k == 0 else p.print_speed_mm_s
            from_top = p.raft_layers - 1 - k
            angle = -45.0 if from_top % 2 == 0 else 45.0
            inner = as_multipolygon(area.buffer(-wk / 2, **MITRE))
            segs = hatch_paths(inner, wk, angle, min_length=wk)
            wb = wk
        roads += [Road(s, wb, h, Feature.SUPPORT, speed) for s in segs]
        layers.append(RaftLayer(number=k - p.raft_layers, z=z, height=h,
                                roads=tuple(roads), footprint=area))
    return layers


def build_skirt(first_region, profile, height: float) -> list[Road]:
    """One loop ``SKIRT_DISTANCE`` around the first layer (``height`` thick),
    when there is no raft."""
    p = profile.process
    if p.raft:
        return []
    area = footprint(first_region, SKIRT_DISTANCE + p.road_width_mm / 2)
    return [Road(loop, p.road_width_mm, height, Feature.SKIRT,
                 p.first_layer_speed_mm_s, closed=True) for loop in loops_of(area)]
