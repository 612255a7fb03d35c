"""Path ordering, travels and retraction.

Ordering is greedy nearest-neighbour over *entries*: an open path can be
entered at either end (and is then printed from there), a closed loop at
any of its vertices (it is rotated to start there).  Entries live in a k-d
tree that is rebuilt from the unvisited ones whenever half of them are
used, so a layer of n paths costs O(n log n), not O(n^2).

A loop can instead be given its seam (``fixed``): it is then entered
there only.  ``place_seams`` puts the seams of loops at the point of each
loop nearest a target far behind the part (the same place layer after
layer, so the seams line up), outside an area to avoid (the QR code's
square) wherever the loop leaves that area.

``simplify_paths`` merges near-collinear points: Douglas-Peucker at
``MERGE_TOL`` (5 um, far below what a printer resolves), a loop's first
point included, so no road moves more than that from the path it was given.

Travel and retraction (``with_travels``): a travel whose straight line
stays in the layer's region needs no retraction (a hop over the part's own
area oozes onto the part).  One that leaves it (crosses a groove, a notch)
is *combed* where it can: each piece of the line outside the comb area
(the region inside its outer walls' centrelines) that leaves and re-enters
it through the same ring is replaced by the shorter arc of that ring, so
the nozzle goes round the groove over the wall just printed.  The combed
path must stay in the region and be at most ``COMB_RATIO`` x the straight
line + ``COMB_EXTRA`` long; otherwise (air between islands, a long way
round) the travel retracts when longer than ``process.retract_min_travel_mm``
and then also lifts by ``process.z_hop_mm``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import shapely
from scipy.spatial import cKDTree

from .layer import Road, Travel, as_multipolygon

MAX_LOOP_ENTRIES = 64   # vertices of a loop offered as its start (evenly spread)
INSIDE_TOL = 1e-3       # mm: a travel along the region's edge is inside
MERGE_TOL = 0.005       # mm: merged points keep a road this close to its path
SEAM_SNAP = 0.1         # mm: a seam this close to a vertex of its loop is put on it
SEAM_CLEAR = 0.02       # mm: a seam outside ``avoid`` is at least this far from it
SEAM_BEHIND = 50.0      # mm: the seams' target is this far behind (+y) a point
COMB_RATIO = 2.0        # a combed travel is at most this x the straight line ...
COMB_EXTRA = 5.0        # ... + this (mm), else it retracts
COMB_SIMPLIFY = 0.15    # mm: a combed path is straightened this much (if it stays inside)


def order_paths(paths: Sequence[np.ndarray], closed: Sequence[bool], start,
                fixed: Sequence[bool] | None = None,
                ) -> tuple[list[int], list[np.ndarray], np.ndarray, list[bool]]:
    """Nearest-neighbour print order of ``paths`` from ``start`` (x, y).

    Returns (order, oriented paths in that order, end position, reversed):
    a closed path (last point == first) is rotated to start at its entry
    vertex; an open path is reversed (flag True) when entered at its end.
    A path with ``fixed[i]`` is entered at its first point only (a loop's
    seam, placed by ``place_seams``).
    """
    n = len(paths)
    pos = np.asarray(start, dtype=float)[:2]
    if n == 0:
        return [], [], pos, []
    xy, owner, vert = [], [], []
    for i, (p, c) in enumerate(zip(paths, closed)):
        if fixed is not None and fixed[i]:
            idx = np.array([0])
        elif c:
            m = len(p) - 1
            idx = np.unique(np.linspace(0, m - 1, min(m, MAX_LOOP_ENTRIES)).round().astype(int))
        else:
            idx = np.array([0, len(p) - 1])
        xy.append(p[idx])
        owner.append(np.full(len(idx), i))
        vert.append(idx)
    xy = np.concatenate(xy)
    owner = np.concatenate(owner)
    vert = np.concatenate(vert)

    visited = np.zeros(n, dtype=bool)
    live = np.arange(len(xy))           # entries in the current tree
    tree = cKDTree(xy)
    left_at_build, used_since = n, 0
    order, out, flipped = [], [], []
    for _ in range(n):
        if used_since * 2 >= left_at_build:
            # half the paths the tree knows are done: rebuild it from the rest
            live = live[~visited[owner[live]]]
            tree = cKDTree(xy[live])
            left_at_build, used_since = n - len(order), 0
        k, pick = 8, -1
        while pick < 0:
            kk = min(k, len(live))
            _, j = tree.query(pos, k=kk)
            j = np.atleast_1d(j)
            j = j[j < len(live)]
            ok = ~visited[owner[live[j]]]
            if ok.any():
                pick = int(live[j[np.argmax(ok)]])
            elif kk >= len(live):  # pragma: no cover - live always holds the unvisited
                raise AssertionError("order_paths lost a path")
            else:
                k *= 4
        i = int(owner[pick])
        visited[i] = True
        used_since += 1
        p = paths[i]
        v = int(vert[pick])
        if closed[i]:
            if v:
                p = np.concatenate([p[v:-1], p[:v + 1]])
        elif v:
            p = p[::-1]
        order.append(i)
        out.append(p)
        flipped.append(bool(v) and not closed[i])
        pos = p[-1]
    return order, out, pos, flipped


def order_roads(roads: Sequence[Road], start, fixed: Sequence[bool] | None = None,
                ) -> tuple[list[Road], np.ndarray]:
    """``order_paths`` for ready-made roads: (roads in print order, end)."""
    order, oriented, end, flipped = order_paths([r.points for r in roads],
                                                [r.closed for r in roads], start, fixed)
    out = []
    for i, xy, f in zip(order, oriented, flipped):
        if f:
            out.append(roads[i].reversed())
        elif roads[i].closed and roads[i].widths is not None:  # pragma: no cover
            raise ValueError("a closed road has one width")
        else:
            out.append(dataclasses.replace(roads[i], points=xy))
    return out, end


def order_islands(entries: Sequence[np.ndarray], start) -> list[int]:
    """Order of islands, each offered at its own points (e.g. its outline)."""
    n = len(entries)
    if n <= 1:
        return list(range(n))
    paths = [np.vstack([e, e[:1]]) for e in entries]
    order, _, _, _ = order_paths(paths, [True] * n, start)
    return order


def _batch(paths: Sequence[np.ndarray], make):
    """``paths`` as one shapely array (``make`` = linestrings | linearrings)."""
    lens = np.fromiter((len(p) for p in paths), dtype=np.int64, count=len(paths))
    return make(np.concatenate(paths), indices=np.repeat(np.arange(len(paths)), lens))


def _unbatch(geoms) -> list[np.ndarray]:
    xy, j = shapely.get_coordinates(geoms, return_index=True)
    counts = np.bincount(j, minlength=len(geoms))
    return np.split(xy, np.cumsum(counts)[:-1])


def simplify_paths(paths: Sequence[np.ndarray], closed: Sequence[bool] | bool,
                   tol: float = MERGE_TOL) -> list[np.ndarray]:
    """``paths`` with their near-collinear points merged: each within ``tol``
    of the path it replaces (Douglas-Peucker, one GEOS call for all; a
    closed path -- last point == first -- may lose its first point too)."""
    out = list(paths)
    if not out or tol <= 0:
        return out
    closed = np.broadcast_to(np.asarray(closed, dtype=bool), (len(out),))
    for ring, make, least in ((True, shapely.linearrings, 4), (False, shapely.linestrings, 2)):
        sel = [i for i in np.flatnonzero(closed == ring) if len(out[i]) > least]
        if not sel:
            continue
        simple = shapely.simplify(_batch([out[i] for i in sel], make), tol,
                                  preserve_topology=False)
        for i, q in zip(sel, _unbatch(simple)):
            if len(q) >= least:
                out[i] = q
    return out


def place_seams(loops: Sequence[np.ndarray], target, avoid=None,
                margin: float = 0.0) -> list[np.ndarray]:
    """Each closed loop rotated to start at its seam: its point nearest
    ``target`` (x, y) -- on its part more than ``margin`` outside ``avoid``
    (a polygon) when it has one, else on its part more than ``SEAM_CLEAR``
    outside it.  A seam
    within ``SEAM_SNAP`` of a vertex is put on the vertex, else a vertex is
    inserted there."""
    if not len(loops):
        return []
    rings = _batch(list(loops), shapely.linestrings)
    cand = rings
    snap = np.ones(len(loops), dtype=bool)
    if avoid is not None and not avoid.is_empty:
        # the margin; else clear of the edge by more than a snap; else just
        # outside (and then not snapped to a vertex, which may be inside)
        areas = [shapely.buffer(avoid, SEAM_CLEAR, join_style="mitre"),
                 shapely.buffer(avoid, 2 * SEAM_SNAP, join_style="mitre")]
        if margin > 2 * SEAM_SNAP:
            areas.append(shapely.buffer(avoid, margin, join_style="mitre"))
        hit = np.flatnonzero(shapely.intersects(areas[-1], rings))
        cand = rings.copy()
        for level, area in enumerate(areas):    # the widest last: it wins where it can
            if not len(hit):
                break
            outside = shapely.difference(rings[hit], area)
            ok = ~shapely.is_empty(outside)
            cand[hit[ok]] = outside[ok]
            snap[hit[ok]] = level > 0
    tp = shapely.points(np.asarray(target, dtype=float)[:2])
    near = shapely.get_coordinates(shapely.get_point(shapely.shortest_line(cand, tp), 0))
    at = shapely.line_locate_point(rings, shapely.points(near))
    out = []
    for p, q, s, may_snap in zip(loops, near, at, snap):
        seg = np.hypot(*np.diff(p, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(p) - 2))
        d0, d1 = np.hypot(*(p[k] - q)), np.hypot(*(p[k + 1] - q))
        if min(d0, d1) <= (SEAM_SNAP if may_snap else 1e-6):
            v = k if d0 <= d1 else k + 1
            v = 0 if v == len(p) - 1 else v
            out.append(np.concatenate([p[v:-1], p[:v + 1]]) if v else p)
        else:
            out.append(np.concatenate([q[None], p[k + 1:-1], p[:k + 1], q[None]]))
    return out


def seam_target(bounds) -> np.ndarray:
    """Where the first layer's seams go: behind (+y) the middle of
    ``bounds`` (xmin, ymin, xmax, ymax) -- the rear of every loop."""
    x0, y0, x1, y1 = bounds
    return np.array([(x0 + x1) / 2, y1 + SEAM_BEHIND])


class _Comb:
    """Travel paths inside a comb area, round what they would cross."""

    def __init__(self, comb):
        rings = [shapely.get_coordinates(r) for r in shapely.get_parts(
            shapely.get_rings(shapely.get_parts(as_multipolygon(comb))))]
        self.rings = [r for r in rings if len(r) >= 4]
        self.ok = bool(self.rings)
        if not self.ok:
            return
        self.cum = [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(r, axis=0).T))])
                    for r in self.rings]
        self.p0 = np.concatenate([r[:-1] for r in self.rings])
        self.p1 = np.concatenate([r[1:] for r in self.rings])
        self.ring = np.concatenate([np.full(len(r) - 1, k) for k, r in enumerate(self.rings)])
        self.arc0 = np.concatenate([c[:-1] for c in self.cum])
        self.tree = shapely.STRtree(shapely.linestrings(np.stack([self.p0, self.p1], axis=1)))
        self.area = as_multipolygon(comb)
        shapely.prepare(self.area)

    def _arc(self, r: int, s1: float, s2: float) -> np.ndarray:
        """The vertices of ring r strictly between arc positions s1 and s2,
        the shorter way round."""
        cum, xy = self.cum[r], self.rings[r][:-1]
        per = cum[-1]
        a = cum[:-1]
        fwd = (s2 - s1) % per
        if fwd <= per - fwd:
            rel = (a - s1) % per
            sel = (rel > 0) & (rel < fwd)
        else:
            rel = (s1 - a) % per
            sel = (rel > 0) & (rel < per - fwd)
        idx = np.flatnonzero(sel)
        return xy[idx[np.argsort(rel[idx])]]

    def paths(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray | None]:
        """For each travel a[i] -> b[i]: its combed path (M, 2), a to b, or
        None where it would leave the comb area through one ring and come
        back through another (air, another island)."""
        n = len(a)
        out: list[np.ndarray | None] = [None] * n
        if not self.ok or n == 0:
            return out
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        ti, ei = self.tree.query(lines, predicate="intersects")
        d = (b - a)[ti]
        e = self.p1[ei] - self.p0[ei]
        w = self.p0[ei] - a[ti]
        den = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
        par = np.abs(den) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
            u = (w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]) / den
        bad = np.zeros(n, dtype=bool)
        bad[ti[par]] = True                     # runs along an edge: not combed
        t, u = np.clip(np.nan_to_num(t), 0, 1), np.clip(np.nan_to_num(u), 0, 1)
        pt = a[ti] + t[:, None] * d
        arc = self.arc0[ei] + u * np.hypot(*e.T)
        rid = self.ring[ei]
        a_in = shapely.contains_xy(self.area, a[:, 0], a[:, 1])
        order = np.lexsort((t, ti))
        ti, t, pt, arc, rid = ti[order], t[order], pt[order], arc[order], rid[order]
        # a line through a vertex crosses both its edges there: count it once
        dup = np.zeros(len(ti), dtype=bool)
        dup[1:] = ((ti[1:] == ti[:-1]) & (rid[1:] == rid[:-1])
                   & (np.hypot(*(pt[1:] - pt[:-1]).T) < 1e-9))
        ti, t, pt, arc, rid = ti[~dup], t[~dup], pt[~dup], arc[~dup], rid[~dup]
        cuts = np.searchsorted(ti, np.arange(n + 1))
        for i in range(n):
            if bad[i]:
                continue
            lo, hi = cuts[i], cuts[i + 1]
            path = [a[i][None]]
            inside = bool(a_in[i])
            j = lo
            ok = True
            while j < hi:
                if not inside:                  # (re-)entering: straight there
                    path.append(pt[j][None])
                    inside, j = True, j + 1
                    continue
                if j + 1 >= hi:                 # leaves and ends outside: straight on
                    break
                # back in through the same ring (islands inside a hole are
                # passed over: the way round the hole goes round them too)
                back = j + 1 + np.flatnonzero(rid[j + 1:hi] == rid[j])
                if not len(back):
                    ok = False
                    break
                k = int(back[0])
                path += [pt[j][None], self._arc(int(rid[j]), arc[j], arc[k]), pt[k][None]]
                j = k + 1
            if ok:
                path.append(b[i][None])
                p = np.concatenate(path)
                keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-6])
                keep[-1] = True
                out[i] = p[keep]
        return out


def with_travels(roads: Sequence[Road], region, start, *, retract_min: float,
                 z_hop: float, retract_all: bool = False, comb=None) -> list[Road | Travel]:
    """Interleave ``roads`` with the travels between them (from ``start``).

    A travel whose straight line leaves ``region`` is combed through
    ``comb`` (an area inside the region, e.g. inside its outer walls'
    centrelines, or a list of such areas tried in turn) where it can; it retracts when it is longer than
    ``retract_min`` and neither its line nor its combed path stays in the
    region (or, with ``retract_all``, whenever it is longer).
    """
    moves: list[Road | Travel] = []
    if not roads:
        return moves
    starts = np.array([r.start for r in roads])
    prev = np.vstack([np.asarray(start, dtype=float)[:2],
                      np.array([r.end for r in roads[:-1]], dtype=float).reshape(-1, 2)])
    lengths = np.hypot(*(starts - prev).T)
    need = lengths > 1e-6
    retract = np.zeros(len(roads), dtype=bool)
    via: list[np.ndarray | None] = [None] * len(roads)
    long = need & (lengths > retract_min)
    if long.any():
        if retract_all:
            retract = long
        else:
            area = as_multipolygon(region)
            if area.is_empty:
                retract = long
            else:
                area = area.buffer(INSIDE_TOL)
                shapely.prepare(area)
                segs = shapely.linestrings(np.stack([prev[long], starts[long]], axis=1))
                retract[long] = ~shapely.contains(area, segs)
                if comb is not None and retract.any():
                    combs = comb if isinstance(comb, (list, tuple)) else [comb]
                    _comb_travels(prev, starts, lengths, retract, via, area, combs)
    for k, road in enumerate(roads):
        if need[k]:
            moves.append(Travel(prev[k].copy(), starts[k].copy(), retract=bool(retract[k]),
                                hop=float(z_hop) if retract[k] else 0.0, via=via[k]))
        moves.append(road)
    return moves


def _comb_travels(prev, starts, lengths, retract, via, area, comb) -> None:
    """Comb the travels marked in ``retract`` through each area of ``comb``
    in turn: those whose path stays in ``area`` (prepared) and is short
    enough are no longer retracted and get their ``via`` points (in place)."""
    for where in comb:
        idx = np.flatnonzero(retract)
        if not len(idx):
            return
        comber = _Comb(where)
        if not comber.ok:
            continue
        got = comber.paths(prev[idx], starts[idx])
        cand = [(k, p) for k, p in zip(idx, got) if p is not None and len(p) > 2]
        if not cand:
            continue
        ks = np.array([k for k, _ in cand])
        raw = _batch([p for _, p in cand], shapely.linestrings)
        simple = shapely.simplify(raw, COMB_SIMPLIFY, preserve_topology=False)
        fits = shapely.contains(area, simple)
        lines = np.where(fits, simple, raw)
        fine = (fits | shapely.contains(area, raw)) & (
            shapely.length(lines) <= COMB_RATIO * lengths[ks] + COMB_EXTRA)
        for k, line, f in zip(ks, lines, fine):
            if f:
                retract[k] = False
                via[k] = shapely.get_coordinates(line)[1:-1]
