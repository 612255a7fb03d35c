"""Path ordering, travels and retraction.

Ordering is greedy nearest-neighbour over *entries*: an open path can be
entered at either end (and is then printed from there), a closed loop at
any of its vertices (it is rotated to start there).  Entries live in a k-d
tree that is rebuilt from the unvisited ones whenever half of them are
used, so a layer of n paths costs O(n log n), not O(n^2).

A travel retracts when it is longer than ``process.retract_min_travel_mm``
and leaves the layer's region on its way (crosses a groove, the air
between islands); then it also lifts by ``process.z_hop_mm``.  A short hop
over the part's own area oozes onto the part and needs no retraction.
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


def order_paths(paths: Sequence[np.ndarray], closed: Sequence[bool], start,
                ) -> tuple[list[int], list[np.ndarray], np.ndarray, list[bool]]:
    """Nearest-neighbour print order of ``paths`` from ``start`` (x, y).

    Returns (order, oriented paths in that order, end position, reversed):
    a closed path (last point == first) is rotated to start at its entry
    vertex; an open path is reversed (flag True) when entered at its end.
    """
    n = len(paths)
    pos = np.asarray(start, dtype=float)[:2]
    if n == 0:
        return [], [], pos, []
    xy, owner, vert = [], [], []
    for i, (p, c) in enumerate(zip(paths, closed)):
        if c:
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


def order_roads(roads: Sequence[Road], start) -> tuple[list[Road], np.ndarray]:
    """``order_paths`` for ready-made roads: (roads in print order, end)."""
    order, oriented, end, flipped = order_paths([r.points for r in roads],
                                                [r.closed for r in roads], start)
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


def with_travels(roads: Sequence[Road], region, start, *, retract_min: float,
                 z_hop: float, retract_all: bool = False) -> list[Road | Travel]:
    """Interleave ``roads`` with the travels between them (from ``start``).

    Retraction: a travel longer than ``retract_min`` whose straight line
    leaves ``region`` (or any such travel with ``retract_all``).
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
    for k, road in enumerate(roads):
        if need[k]:
            moves.append(Travel(prev[k].copy(), starts[k].copy(), retract=bool(retract[k]),
                                hop=float(z_hop) if retract[k] else 0.0))
        moves.append(road)
    return moves
