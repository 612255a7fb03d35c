"""Walls (perimeters) and gap fill of one island of a layer.

Wall i's centreline is the boundary of the region eroded by w/2 + i*w
(w = road width): the first wall's road lies exactly inside the edge, each
further wall exactly inside the previous one.  Erosion uses mitre joins, so
the square grooves of a QR code stay square (the road turns sharply around
a groove corner and fills the corner, it never enters the groove); coverage
is computed with round joins, which is what a round nozzle lays down.

A part of the eroded region thinner than ``MIN_LOOP`` road widths gets no
loop (the loop's two sides would lie on top of each other).  What no wall
can reach -- a thin ridge, the middle road of a 1.2 mm wall between two
grooves, the crossing of such walls -- is *gap fill*: its medial axis
(from the Voronoi diagram of its densified boundary) printed as one road
whose width follows the gap's local width, between ``MIN_GAP`` and
``MAX_GAP`` road widths.  A road never leaves the region: its half-width is
at most the distance from its centreline to the gap's edge.

The area inside the innermost wall's inner edge is handed on for infill,
except its parts narrower than ``MIN_HATCH`` road widths (the 0.8 mm left
inside the walls of a 2.4 mm white area of a QR code): hatching those
leaves triangles unfilled at every line end, so they get concentric loops
(and gap fill) to their middle instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon

from .layer import as_multipolygon

MIN_LOOP = 0.5     # eroded parts thinner than this x w get no wall loop
MIN_HATCH = 6.0    # infill parts narrower than this x w are filled by concentric loops
MIN_GAP = 0.6      # gap fill roads: at least this x w wide ...
MAX_GAP = 1.6      # ... at most this x w
WIDTH_STEP = 0.02  # gap-fill widths are rounded to this (mm) to make whole roads
SIMPLIFY = 0.005   # mm: centrelines are simplified by this much at most
MITRE = dict(join_style="mitre", mitre_limit=4.0)


@dataclass(frozen=True, eq=False)
class Perimeters:
    """The walls and gap fill of an island, and what is left for infill."""

    walls: tuple[tuple[np.ndarray, ...], ...]   # walls[depth] = closed loops (N, 2), last == first
    gap_fill: tuple[tuple[np.ndarray, float], ...]  # (polyline (N, 2), width mm)
    infill_area: MultiPolygon                   # inside the innermost wall's inner edge
    narrow_loops: tuple[np.ndarray, ...] = ()   # concentric fill of parts too narrow to hatch


def opening(geom, r: float):
    """Morphological opening by r with mitre joins: removes parts thinner
    than 2r, keeps rectilinear shapes exactly."""
    if geom.is_empty or r <= 0:
        return geom
    return geom.buffer(-r, **MITRE).buffer(r, **MITRE)


def loops_of(geom) -> list[np.ndarray]:
    """Every ring (exteriors CCW, holes CW) as a closed (N, 2) array."""
    geom = as_multipolygon(geom)
    if geom.is_empty:
        return []
    geom = shapely.orient_polygons(geom)
    out = []
    for poly in geom.geoms:
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:, :2]
            if len(xy) >= 4:
                out.append(xy)
    return out


def concentric_loops(area, w: float, count: int):
    """Up to ``count`` concentric loops inside ``area``.

    Returns (loops per depth, the gaps they cannot reach, what is left
    inside the last loop's inner edge)."""
    walls: list[tuple[np.ndarray, ...]] = []
    gaps = []
    last = as_multipolygon(area)  # still to fill; its edge is the previous loop's inner edge
    for _ in range(count):
        if last.is_empty:
            break
        centre = as_multipolygon(opening(last.buffer(-w / 2, **MITRE), MIN_LOOP * w / 2))
        if centre.is_empty:
            gaps.append(last)
            last = MultiPolygon()
            break
        centre = as_multipolygon(shapely.simplify(centre, SIMPLIFY, preserve_topology=True))
        gaps.append(last.difference(centre.buffer(w / 2, quad_segs=8)))
        walls.append(tuple(loops_of(centre)))
        last = as_multipolygon(centre.buffer(-w / 2, **MITRE))
    return walls, gaps, last


def generate_perimeters(region, width: float, count: int) -> Perimeters:
    """Walls, gap fill and infill area of ``region`` (usually one island)."""
    w = float(width)
    walls, gaps, last = concentric_loops(region, w, count)
    narrow_loops: list[np.ndarray] = []
    if count > 0 and not last.is_empty:
        # parts too narrow to hatch well get concentric loops to their middle
        infill = as_multipolygon(opening(last, MIN_HATCH * w / 2))
        narrow = as_multipolygon(last.difference(infill))
        if not narrow.is_empty:
            loops, more_gaps, rest = concentric_loops(narrow, w, int(MIN_HATCH) + 2)
            narrow_loops = [loop for depth in loops for loop in depth]
            gaps += more_gaps + ([rest] if not rest.is_empty else [])
    else:
        infill = as_multipolygon(opening(last, 0.5 * w))
        if not last.is_empty:
            gaps.append(last.difference(infill))
    gap_area = as_multipolygon(opening(shapely.union_all(gaps), MIN_GAP * w / 2 * 0.999)) \
        if gaps else MultiPolygon()
    fill = tuple(gap_fill_roads(gap_area, MIN_GAP * w, MAX_GAP * w)) if not gap_area.is_empty else ()
    return Perimeters(walls=tuple(walls), gap_fill=fill, infill_area=infill,
                      narrow_loops=tuple(narrow_loops))


# ---------------------------------------------------------------- gap fill

class _BoundaryDistance:
    """Exact distance to an area's boundary, for many points at once."""

    def __init__(self, area):
        c = []
        for ring in shapely.get_parts(shapely.get_rings(shapely.get_parts(as_multipolygon(area)))):
            xy = shapely.get_coordinates(ring)
            c.append(np.stack([xy[:-1], xy[1:]], axis=1))
        self.tree = shapely.STRtree(shapely.linestrings(np.concatenate(c)))

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        _, d = self.tree.query_nearest(shapely.points(xy), return_distance=True, all_matches=False)
        return np.asarray(d)


def medial_axis(area, min_width: float, step: float,
                distance: _BoundaryDistance | None = None) -> list[np.ndarray]:
    """Approximate medial axis of ``area`` where it is at least
    ``min_width`` wide, as polylines.

    The Voronoi edges of the boundary sampled every ``step`` that lie inside
    the area are its medial axis (the edges between neighbouring samples
    cross the boundary and are dropped, with everything nearer the boundary
    than min_width/2).  One qhull call and array operations; no per-point
    Python.
    """
    from scipy.spatial import Voronoi

    area = as_multipolygon(area)
    if area.is_empty:
        return []
    distance = distance or _BoundaryDistance(area)
    pts = shapely.get_coordinates(shapely.segmentize(area.boundary, step))
    pts = np.unique(np.round(pts, 9), axis=0)
    if len(pts) < 4:
        return []
    try:
        vor = Voronoi(pts)
    except Exception:  # qhull refuses degenerate input (all points on a line)
        return []
    ridges = np.asarray(vor.ridge_vertices, dtype=np.int64)
    ridges = ridges[(ridges >= 0).all(axis=1)]
    if len(ridges) == 0:
        return []
    verts = vor.vertices
    shapely.prepare(area)
    inside = shapely.contains_xy(area, verts[:, 0], verts[:, 1])
    used = np.unique(ridges[inside[ridges].all(axis=1)])
    deep = np.zeros(len(verts), dtype=bool)
    if len(used):
        deep[used] = distance(verts[used]) >= min_width / 2 * 0.999
    ridges = ridges[deep[ridges].all(axis=1)]
    if len(ridges) == 0:
        return []
    edges = shapely.linestrings(verts[ridges])
    edges = edges[shapely.contains(area, edges)]
    if len(edges) == 0:
        return []
    lines = shapely.get_parts(shapely.line_merge(shapely.multilinestrings(edges)))
    return [np.asarray(ln.coords)[:, :2] for ln in lines if ln.length > 0]


def gap_fill_roads(area, min_width: float, max_width: float) -> list[tuple[np.ndarray, float]]:
    """Centreline roads filling ``area``: (polyline, width) pieces whose
    width is the local width of the area (rounded, clamped)."""
    area = as_multipolygon(area)
    if area.is_empty:
        return []
    step = min_width / 3
    distance = _BoundaryDistance(area)
    lines = medial_axis(area, min_width, step, distance)
    out: list[tuple[np.ndarray, float]] = []
    if not lines:
        return out
    geoms = shapely.segmentize(shapely.simplify([shapely.linestrings(x) for x in lines], SIMPLIFY), step)
    coords, index = shapely.get_coordinates(geoms, return_index=True)
    half = distance(coords)
    for k in range(len(geoms)):
        sel = index == k
        xy, hk = coords[sel], half[sel]
        if len(xy) < 2:
            continue
        seg_w = 2 * np.minimum(hk[:-1], hk[1:])
        seg_w = np.round(np.clip(seg_w, min_width, max_width) / WIDTH_STEP) * WIDTH_STEP
        # one road per run of equal width
        cuts = np.flatnonzero(np.diff(seg_w)) + 1
        starts = np.concatenate([[0], cuts])
        stops = np.concatenate([cuts, [len(seg_w)]])
        for a, b in zip(starts, stops):
            out.append((xy[a:b + 1].copy(), float(seg_w[a])))
    return out
