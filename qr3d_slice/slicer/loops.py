"""Chain contour pieces into closed, oriented loops and loops into polygons.

* `link_terminals`: a piece that ends on a patch edge continues on the
  neighbouring patch (or across a seam, or -- on a composite slab -- on the
  wall of the next patch): its end is matched with the nearest piece start
  of the same plane within a tolerance, greedily by distance.  An end that
  finds no start is a QR3DError naming the patch, the plane and the point
  (the surfaces do not close there).
* `order_loops`: every node then has one successor and one predecessor;
  the loops are ordered by list ranking (pointer jumping), vectorised.
* `rings_to_polygons`: loops are counter-clockwise around material and
  clockwise around holes (marching.py); each hole goes to the smallest
  outer loop containing it.  The result is checked with shapely; an invalid
  result is only repaired with make_valid after a warning that says so.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from shapely.geometry import MultiPolygon, Polygon

from ..errors import QR3DError

# mm^2: a loop enclosing less (a square of 0.01 mm) holds nothing a road could
# print, and its orientation is noise (rings_to_polygons)
DEGENERATE_AREA = 1e-4
LINK = 2        # chord kind: a zero-length join of two pieces (its start is dropped)


class SectionWarning(UserWarning):
    """A layer needed a repair (make_valid) or a point could not be refined."""


def link_terminals(plane: np.ndarray, xy: np.ndarray, succ: np.ndarray, chord: np.ndarray,
                   tol: float, describe) -> None:
    """Join piece ends to piece starts of the same plane (in place)."""
    n = len(succ)
    has_pred = np.zeros(n, dtype=bool)
    has_pred[succ[succ >= 0]] = True
    tails = np.flatnonzero(succ < 0)
    heads = np.flatnonzero(~has_pred)
    if not len(tails) and not len(heads):
        return
    if len(tails) != len(heads) or not len(heads):
        bad = tails[0] if len(tails) > len(heads) else heads[0]
        raise describe(bad, "a contour piece ends on a patch edge where no other piece"
                       " continues (the surfaces do not close there)")
    span = float(np.ptp(xy, axis=0).max()) + 1.0
    key_t = np.column_stack([xy[tails], plane[tails] * 10.0 * span])
    key_h = np.column_stack([xy[heads], plane[heads] * 10.0 * span])
    tree_t, tree_h = cKDTree(key_t), cKDTree(key_h)
    d = tree_t.sparse_distance_matrix(tree_h, tol, output_type="ndarray")
    order = np.argsort(d["v"], kind="stable")
    ti, hi = d["i"][order], d["j"][order]
    # the common case: every end has exactly one start near it, and vice versa
    ct = np.bincount(ti, minlength=len(tails))
    ch = np.bincount(hi, minlength=len(heads))
    if np.all(ct == 1) and np.all(ch == 1):
        mt, mh = ti, hi
    else:
        used_t = np.zeros(len(tails), dtype=bool)
        used_h = np.zeros(len(heads), dtype=bool)
        mt_l, mh_l = [], []
        for a, b in zip(ti.tolist(), hi.tolist()):
            if used_t[a] or used_h[b]:
                continue
            used_t[a] = used_h[b] = True
            mt_l.append(a)
            mh_l.append(b)
        mt, mh = np.array(mt_l, dtype=np.int64), np.array(mh_l, dtype=np.int64)
        if len(mt) < len(tails):
            free = np.ones(len(tails), dtype=bool)
            free[mt] = False
            raise describe(tails[np.flatnonzero(free)[0]], "a contour piece ends on a patch"
                           " edge where no other piece continues within"
                           f" {tol:.3g} mm (the surfaces do not close there)")
    succ[tails[mt]] = heads[mh]
    chord[tails[mt]] = LINK


OPEN = 3        # chord kind: from an open piece's end back to its start (not a curve)


def close_pieces(succ: np.ndarray, chord: np.ndarray) -> np.ndarray:
    """Close every open piece (a contour from one patch edge to another) by a
    chord from its end back to its start, of kind OPEN (in place), so that
    the graph is one of cycles; returns the mask of the pieces' starts."""
    n = len(succ)
    has_pred = np.zeros(n, dtype=bool)
    has_pred[succ[succ >= 0]] = True
    pred = np.arange(n)
    pred[succ[succ >= 0]] = np.flatnonzero(succ >= 0)
    root = np.where(has_pred, pred, np.arange(n))
    # pointer jumping back to each piece's start (log2 n rounds reach it; on
    # closed loops it never settles, but only the pieces' ends are read)
    for _ in range(n.bit_length() + 1):
        root = root[root]
    tails = np.flatnonzero(succ < 0)
    succ[tails] = root[tails]
    chord[tails] = OPEN
    start = np.zeros(n, dtype=bool)
    start[root[tails]] = True
    return start


def order_loops(succ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(loop label, rank in loop) of every node of a graph of disjoint cycles."""
    n = len(succ)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    g = coo_matrix((np.ones(n), (np.arange(n), succ)), shape=(n, n))
    n_lab, lab = connected_components(g, directed=True, connection="weak")
    rep = np.full(n_lab, n, dtype=np.int64)
    np.minimum.at(rep, lab, np.arange(n))
    pred = np.empty(n, dtype=np.int64)
    pred[succ] = np.arange(n)
    nxt = succ.copy()
    nxt[pred[rep]] = -1                      # break every cycle before its representative
    idx = np.arange(n)
    ptr = np.where(nxt >= 0, nxt, idx)
    dist = (nxt >= 0).astype(np.int64)
    while True:
        nptr = ptr[ptr]
        if np.array_equal(nptr, ptr):
            break
        dist = dist + dist[ptr]
        ptr = nptr
    size = np.bincount(lab, minlength=n_lab)
    return lab, size[lab] - 1 - dist


def signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def clean_ring(xy: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Drop consecutive (cyclic) points closer than eps."""
    if len(xy) < 2:
        return xy
    d = np.linalg.norm(xy - np.roll(xy, 1, axis=0), axis=1)
    keep = d > eps
    if not keep.any():
        return xy[:1]
    return xy[keep]


def rings_to_polygons(rings: list[np.ndarray], where: str = "") -> MultiPolygon:
    """Counter-clockwise rings bound material, clockwise rings holes.

    A ring enclosing less than DEGENERATE_AREA is dropped first: where a plane
    grazes the surface (a groove's rim at its height) the contour can close
    on itself in a fold of no width, whose orientation means nothing."""
    rings = [clean_ring(r) for r in rings]
    rings = [r for r in rings if len(r) >= 3]
    areas = np.array([signed_area(r) for r in rings])
    keep = np.abs(areas) >= DEGENERATE_AREA
    rings, areas = [r for r, k in zip(rings, keep) if k], areas[keep]
    if not rings:
        return MultiPolygon()
    outer = [r for r, a in zip(rings, areas) if a > 0]
    holes = [r for r, a in zip(rings, areas) if a < 0]
    shells = [Polygon(r) for r in outer]
    owner: dict[int, list[np.ndarray]] = {k: [] for k in range(len(shells))}
    orphans = 0
    if holes and shells:
        tree = shapely.STRtree(shells)
        pts = shapely.points(np.array([h[0] for h in holes]))
        hole_idx, shell_idx = tree.query(pts, predicate="within")
        shell_area = np.array([s.area for s in shells])
        best = np.full(len(holes), -1, dtype=np.int64)
        best_area = np.full(len(holes), np.inf)
        for hi_, si in zip(hole_idx.tolist(), shell_idx.tolist()):
            if shell_area[si] < best_area[hi_]:
                best_area[hi_], best[hi_] = shell_area[si], si
        for k, si in enumerate(best.tolist()):
            if si < 0:
                orphans += 1
            else:
                owner[si].append(holes[k])
    else:
        orphans = len(holes)
    polys = [Polygon(outer[k], owner[k]) for k in range(len(outer))]
    mp = MultiPolygon(polys)
    if orphans or not mp.is_valid:
        why = (f"{orphans} hole(s) outside every outer loop" if orphans
               else shapely.is_valid_reason(mp))
        warnings.warn(f"section{(' ' + where) if where else ''}: the loops do not form valid"
                      f" polygons ({why}); repaired with make_valid", SectionWarning, stacklevel=3)
        if orphans:        # even-odd: material where an odd number of rings enclose
            # (pairwise: shapely's symmetric_difference_all is deprecated as wrong, #2027)
            mp = functools.reduce(shapely.symmetric_difference,
                                  [_polygonal(shapely.make_valid(Polygon(r))) for r in rings])
        mp = _polygonal(shapely.make_valid(mp))
    return mp


def _polygonal(g) -> MultiPolygon:
    """The polygons of a geometry (make_valid may add lines and points)."""
    parts = shapely.get_parts(g)
    polys = [p for p in parts if isinstance(p, Polygon) and not p.is_empty]
    for p in parts:
        if isinstance(p, MultiPolygon):
            polys.extend(p.geoms)
        elif p.geom_type == "GeometryCollection":
            polys.extend(_polygonal(p).geoms)
    return MultiPolygon(polys)


def located_error(file, label: str, msg: str) -> QR3DError:
    return QR3DError(file, label, msg)
