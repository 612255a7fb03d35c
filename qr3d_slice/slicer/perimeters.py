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
``MAX_GAP`` road widths (per segment).  A road never leaves the region:
its half-width is at most the distance from its centreline to the gap's
edge.  The short branches the medial axis sends into a gap's corners are
pruned (``SPUR``).

The area inside the innermost wall's inner edge is handed on for infill,
except its parts narrower than ``MIN_HATCH`` road widths (the 0.8 and
2.0 mm left inside the walls of 2.4 and 3.6 mm white areas of a QR code):
hatching those leaves triangles unfilled at every line end, so they get
concentric loops (and gap fill) to their middle instead.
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
SPUR = 0.5         # x w: medial-axis branches shorter than this into corners are dropped
WIDTH_STEP = 0.02  # mm: gap-fill widths are rounded to this
SIMPLIFY = 0.005   # mm: gap-fill centrelines are simplified by this much at most
GAP_PIECE = 0.2    # mm: a gap-fill road changes width at most this often along a straight run
MITRE = dict(join_style="mitre", mitre_limit=4.0)


@dataclass(frozen=True, eq=False)
class Perimeters:
    """The walls and gap fill of an island, and what is left for infill."""

    walls: tuple[tuple[np.ndarray, ...], ...]   # walls[depth] = closed loops (N, 2), last == first
    gap_fill: tuple[tuple[np.ndarray, np.ndarray], ...]  # (polyline (N, 2), widths (N - 1,) mm)
    infill_area: MultiPolygon                   # inside the innermost wall's inner edge
    narrow_loops: tuple[np.ndarray, ...] = ()   # concentric fill of parts too narrow to hatch
    comb_area: MultiPolygon = MultiPolygon()    # inside the outer walls' centrelines (travel)


def opening(geom, r: float):
    """Morphological opening by r with mitre joins: removes parts thinner
    than 2r, keeps rectilinear shapes exactly.  The mitred dilation would
    grow a spike past an acute corner, so the result is clipped to ``geom``
    (an opening never adds anything)."""
    if geom.is_empty or r <= 0:
        return geom
    shrunk = geom.buffer(-r, **MITRE)
    if shrunk.is_empty:
        return shrunk
    # the intersection leaves near-duplicate vertices (1e-16 apart) that
    # make GEOS's next mitre offset divide by zero: drop them
    return shapely.remove_repeated_points(shrunk.buffer(r, **MITRE).intersection(geom), 1e-9)


_POLYGONAL = (shapely.GeometryType.POLYGON, shapely.GeometryType.MULTIPOLYGON)


def polygon_parts(geoms) -> np.ndarray:
    """The non-empty polygons of areal geometries, in order, as an array:
    those of ``as_multipolygon`` of each, without a Python step per polygon
    (the gaps of a QR layer's walls are thousands of corner slivers)."""
    geoms = list(geoms)
    if not geoms:
        return np.empty(0, dtype=object)
    arr = np.empty(len(geoms), dtype=object)
    arr[:] = geoms
    if not np.isin(shapely.get_type_id(arr), _POLYGONAL).all():   # collections: as_multipolygon sorts them
        arr[:] = [as_multipolygon(g) for g in geoms]
    parts = shapely.get_parts(arr)
    return parts[~shapely.is_empty(parts)]


def multipolygon(parts) -> MultiPolygon:
    """A MultiPolygon of polygons (an array), MultiPolygon(list(parts))'s."""
    return shapely.multipolygons(parts) if len(parts) else MultiPolygon()


def disjoint_union(geoms) -> MultiPolygon:
    """The polygons of geometries known not to overlap, as one MultiPolygon
    (no union computed)."""
    return multipolygon(polygon_parts(geoms))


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
    inside the last loop's inner edge, the area inside the first loops'
    centrelines)."""
    walls: list[tuple[np.ndarray, ...]] = []
    first = MultiPolygon()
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
        gaps.append(last.difference(centre.buffer(w / 2, quad_segs=8)))
        if not walls:
            first = centre
        walls.append(tuple(loops_of(centre)))
        last = as_multipolygon(centre.buffer(-w / 2, **MITRE))
    return walls, gaps, last, first


def generate_perimeters(region, width: float, count: int) -> Perimeters:
    """Walls, gap fill and infill area of ``region`` (usually one island)."""
    w = float(width)
    walls, gaps, last, comb = concentric_loops(region, w, count)
    narrow_loops: list[np.ndarray] = []
    if count > 0 and not last.is_empty:
        # parts too narrow to hatch well get concentric loops to their middle
        infill = as_multipolygon(opening(last, MIN_HATCH * w / 2))
        narrow = as_multipolygon(last.difference(infill))
        if not narrow.is_empty:
            loops, more_gaps, rest, _ = concentric_loops(narrow, w, int(MIN_HATCH) + 2)
            narrow_loops = [loop for depth in loops for loop in depth]
            gaps += more_gaps + ([rest] if not rest.is_empty else [])
    else:
        infill = as_multipolygon(opening(last, 0.5 * w))
        if not last.is_empty:
            gaps.append(last.difference(infill))
    # the gaps of successive loops are disjoint (a road lies between them):
    # collect them without a union, drop the corner slivers, then open
    min_w = MIN_GAP * w
    pieces = polygon_parts(gaps)
    pieces = multipolygon(pieces[shapely.area(pieces) >= 0.25 * min_w * min_w])
    gap_area = as_multipolygon(opening(pieces, min_w / 2 * 0.999))
    fill = tuple(gap_fill_roads(gap_area, MIN_GAP * w, MAX_GAP * w, w)) if not gap_area.is_empty else ()
    return Perimeters(walls=tuple(walls), gap_fill=fill, infill_area=infill,
                      narrow_loops=tuple(narrow_loops), comb_area=comb)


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


def medial_axis(area, min_width: float, step: float) -> list[np.ndarray]:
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
    pts = shapely.get_coordinates(shapely.segmentize(area.boundary, step))
    pts = np.unique(np.round(pts, 9), axis=0)
    if len(pts) < 4:
        return []
    try:
        vor = Voronoi(pts)
    except Exception:  # qhull refuses degenerate input (all points on a line)
        return []
    rv = np.asarray(vor.ridge_vertices, dtype=np.int64)
    finite = (rv >= 0).all(axis=1)
    ridges = rv[finite]
    sites = np.asarray(vor.ridge_points, dtype=np.int64)[finite]
    if len(ridges) == 0:
        return []
    verts = vor.vertices
    # a ridge's vertices are equidistant from its two sites, the nearest
    # boundary samples: that is their distance to the boundary, to within
    # step^2 / (8 r) (0.004 mm here) -- exact distances come later
    half = np.linalg.norm(verts[ridges] - pts[sites[:, :1]], axis=2)      # (R, 2)
    ridges = ridges[(half >= min_width / 2 * 0.999).all(axis=1)]
    if len(ridges) == 0:
        return []
    shapely.prepare(area)
    inside = shapely.contains_xy(area, verts[:, 0], verts[:, 1])
    ridges = ridges[inside[ridges].all(axis=1)]
    if len(ridges) == 0:
        return []
    edges = shapely.linestrings(verts[ridges])
    edges = edges[shapely.contains(area, edges)]
    if len(edges) == 0:
        return []
    lines = shapely.get_parts(shapely.line_merge(shapely.multilinestrings(edges)))
    lines = [np.asarray(ln.coords)[:, :2] for ln in lines if ln.length > 0]
    return prune_spurs(lines, SPUR * min_width / MIN_GAP)


def prune_spurs(lines: list[np.ndarray], max_length: float) -> list[np.ndarray]:
    """Drop the short branches of a medial axis that run from a junction
    into a corner (a strip's end has two, a square's centre four).

    A branch shorter than ``max_length`` with a free end goes when another,
    longer line continues from its junction; where every line at a junction
    is such a branch (the X at a pillar's centre), the two longest stay.
    The rest is merged again into long polylines.
    """
    if len(lines) < 2:
        return lines
    ends = np.array([[ln[0], ln[-1]] for ln in lines])                 # (L, 2, 2)
    _, node = np.unique(np.round(ends.reshape(-1, 2), 7), axis=0, return_inverse=True)
    node = node.reshape(-1, 2)
    deg = np.bincount(node.ravel())
    length = np.array([np.linalg.norm(np.diff(ln, axis=0), axis=1).sum() for ln in lines])
    free = deg[node] == 1                                             # (L, 2)
    junction = deg[node] >= 3
    spur = (length < max_length) & ((free[:, 0] & junction[:, 1]) | (free[:, 1] & junction[:, 0]))
    if not spur.any():
        return lines
    hub = np.where(free[:, 0], node[:, 1], node[:, 0])                # a spur's junction
    drop = np.zeros(len(lines), dtype=bool)
    for j in np.unique(hub[spur]):
        at = np.flatnonzero(spur & (hub == j))
        if deg[j] - len(at) >= 1:
            drop[at] = True                                           # a real line goes on
        else:
            drop[at[np.argsort(length[at])][:-2]] = True              # keep the two longest
    kept = [ln for ln, d in zip(lines, drop) if not d]
    merged = shapely.get_parts(shapely.line_merge(shapely.multilinestrings(
        [shapely.linestrings(ln) for ln in kept])))
    return [np.asarray(g.coords)[:, :2] for g in merged if g.length > 0]


def gap_fill_roads(area, min_width: float, max_width: float, road_width: float | None = None
                   ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Centreline roads filling ``area``: (polyline (N, 2), widths (N - 1,))
    with each segment as wide as the area is there (twice the smaller
    distance to the edge along it, rounded to WIDTH_STEP, clamped).

    The width is sampled every ``min_width / 3``; a straight run of the
    centreline is cut into pieces at least ``GAP_PIECE`` long (or the whole
    run when it is shorter), each as wide as its narrowest sample (so the
    road never leaves the area), and straight runs of one width are merged
    into single segments: no segment is shorter than that but at a turn."""
    area = as_multipolygon(area)
    if area.is_empty:
        return []
    step = min_width / 3
    road_width = min_width if road_width is None else road_width
    lines = medial_axis(area, min_width, step)
    if not lines:
        return []
    distance = _BoundaryDistance(area)
    geoms = shapely.segmentize(shapely.simplify([shapely.linestrings(x) for x in lines], SIMPLIFY), step)
    coords, index = shapely.get_coordinates(geoms, return_index=True)
    half = distance(coords)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for k in range(len(geoms)):
        sel = index == k
        xy, hk = coords[sel], half[sel]
        if len(xy) < 2:
            continue
        seg_w = 2 * np.minimum(hk[:-1], hk[1:])
        xy, seg_w = _pieces(xy, seg_w)
        # bins of WIDTH_STEP centred on the road width: a gap exactly one road
        # wide (the middle of a 1.2 mm QR wall) does not flicker between bins
        seg_w = np.clip(seg_w, min_width, max_width)
        seg_w = road_width + np.round((seg_w - road_width) / WIDTH_STEP) * WIDTH_STEP
        # keep a vertex where the width or the direction changes
        d = np.diff(xy, axis=0)
        turn = np.abs(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]) > 1e-9
        keep = np.concatenate([[True], turn | (np.diff(seg_w) != 0), [True]])
        out.append((xy[keep].copy(), seg_w[keep[:-1]].copy()))
    return out


def _pieces(xy: np.ndarray, seg_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples of a polyline (N, 2) with a width per segment, regrouped:
    each straight run cut into floor(run / GAP_PIECE) (at least 1) pieces of
    whole samples, each piece as wide as its narrowest segment."""
    d = np.diff(xy, axis=0)
    seg = np.hypot(*d.T)
    n = len(seg)
    if n < 2:
        return xy, seg_w
    turn = np.abs(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]) > 1e-9
    run = np.concatenate([[0], np.cumsum(turn)])               # run of each segment
    starts = np.flatnonzero(np.concatenate([[True], run[1:] != run[:-1]]))
    m = np.diff(np.append(starts, n))                          # segments per run
    run_len = np.add.reduceat(seg, starts)
    pieces = np.maximum(np.floor(run_len / GAP_PIECE), 1).astype(np.int64)
    j = np.arange(n) - starts[run]                             # index within the run
    piece = (j * pieces[run]) // m[run]
    key = np.concatenate([[True], (run[1:] != run[:-1]) | (piece[1:] != piece[:-1])])
    first = np.flatnonzero(key)
    widths = np.minimum.reduceat(seg_w, first)
    return np.vstack([xy[first], xy[-1:]]), widths
