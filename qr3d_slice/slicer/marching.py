"""Marching the contours z(u, v) = h of one patch through its grid cells.

Per batch of planes (`patch_contours`), all vectorised over (edge, plane)
and (cell, plane) pairs, on a SliceGrid (slice_grid.py):

* crossings: a grid edge crosses plane h where exactly one end has z > h;
  slice_grid.power_roots gives the exact point, with r_u and r_v;
* marching squares: a cell's corners above h (bits 0..3, counter-clockwise
  from (i, j)) pick one or two segments, each running from the edge where
  the corners turn from above to below (counter-clockwise) to the edge
  where they turn back, so the region z > h is on the left in (u, v).  A
  saddle is resolved by z at the cell centre (above: the two above-corners
  are joined).  Mapped through r, "z > h on the left in (u, v)" is
  "material on the left in x, y" for any patch whose r_u x r_v points out
  of the solid: the tangent is z_v r_u - z_u r_v = z x (r_u x r_v).  Loops
  around material are counter-clockwise, holes clockwise;
* walls (a slab's outer sides): the part of the boundary where z > h, run
  counter-clockwise, joins the contour pieces that end on the boundary.

The result is a directed graph (`PatchGraph`, each node one successor) of
crossing nodes and wall nodes; section.py links the pieces of all patches
(loops.py), orders them and refines their chords (chords.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .slice_grid import SliceGrid, power_roots

CONTOUR, WALL = 0, 1    # node kinds, and kinds of the chord to the successor


# ---------------------------------------------------------------- crossings

def _ranges(lo: np.ndarray, hi: np.ndarray, zs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planes k with lo <= zs[k] < hi (an edge or cell with one end above h)."""
    return np.searchsorted(zs, lo, side="left"), np.searchsorted(zs, hi, side="left")


def _expand(k0: np.ndarray, k1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(item, plane) pairs for item ranges [k0, k1)."""
    cnt = np.maximum(k1 - k0, 0)
    item = np.repeat(np.arange(len(k0)), cnt)
    start = np.cumsum(cnt) - cnt
    plane = k0[item] + np.arange(cnt.sum()) - start[item]
    return item, plane


def _unique_sorted(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unique values, inverse) of a sorted array."""
    if not len(e):
        return e, np.zeros(0, dtype=np.int64)
    start = np.concatenate([[True], e[1:] != e[:-1]])
    return e[start], np.cumsum(start) - 1


@dataclass
class PatchGraph:
    """The contour graph of one patch for a batch of planes.

    Nodes are crossings (on grid edges) followed by wall nodes (grid nodes
    on outer sides).  succ[i] is the next node (-1: the piece ends on a patch
    edge); chord[i] says what joins i to succ[i] (CONTOUR or WALL)."""

    grid: SliceGrid
    plane: np.ndarray       # (N,) plane index
    uv: np.ndarray          # (N, 2)
    xyz: np.ndarray         # (N, 3); z = h for wall nodes
    tangent: np.ndarray     # (N, 2) x, y tangent of the contour (z x n), unnormalised
    kind: np.ndarray        # (N,) CONTOUR / WALL
    succ: np.ndarray        # (N,)
    chord: np.ndarray       # (N,) kind of the chord to succ
    box: np.ndarray         # (N, 4) u0, u1, v0, v1 of the cell the chord to succ crosses
    saddles: np.ndarray     # (S, 2) start nodes of the two pieces in each saddle cell


def _tangent(ru: np.ndarray, rv: np.ndarray) -> np.ndarray:
    n = np.cross(ru, rv)
    return np.column_stack([-n[:, 1], n[:, 0]])


# Marching squares: for (case, centre above) up to two (start edge, end edge).
def _table() -> np.ndarray:
    t = -np.ones((16, 2, 2, 2), dtype=np.int64)
    for c in range(16):
        b = [(c >> k) & 1 for k in range(4)]
        starts = [k for k in range(4) if b[k] and not b[(k + 1) % 4]]
        ends = [k for k in range(4) if not b[k] and b[(k + 1) % 4]]
        for ci in (0, 1):
            if len(starts) == 1:
                t[c, ci, 0] = (starts[0], ends[0])
            elif len(starts) == 2:
                for n, s in enumerate(starts):
                    e = (s + 1) % 4 if ci else (s - 1) % 4
                    assert e in ends
                    t[c, ci, n] = (s, e)
    return t


_TABLE = _table()


def patch_contours(grid: SliceGrid, heights: np.ndarray) -> PatchGraph:
    """Crossings, marching-squares segments and wall segments of grid for
    the sorted, already perturbed plane heights."""
    surf = grid.surf
    p, q = surf.degree
    Z = grid.xyz[..., 2]
    nu, nv = Z.shape
    n_ue = (nu - 1) * nv

    # -- u-edges: (i, j) -> (i+1, j), id i*nv + j; v-edges (i, j) -> (i, j+1)
    za_u, zb_u = Z[:-1, :].ravel(), Z[1:, :].ravel()
    za_v, zb_v = Z[:, :-1].ravel(), Z[:, 1:].ravel()
    k0u, k1u = _ranges(np.minimum(za_u, zb_u), np.maximum(za_u, zb_u), heights)
    k0v, k1v = _ranges(np.minimum(za_v, zb_v), np.maximum(za_v, zb_v), heights)
    k0 = np.concatenate([k0u, k0v])
    k1 = np.concatenate([k1u, k1v])
    cnt = np.maximum(k1 - k0, 0)
    off = np.cumsum(cnt) - cnt
    eid, plane = _expand(k0, k1)
    h = heights[plane]
    n_c = len(eid)
    uv = np.empty((n_c, 2))
    xyz = np.empty((n_c, 3))
    tan = np.empty((n_c, 2))
    isu = eid < n_ue
    if isu.any():
        e = eid[isu]
        i, j = np.divmod(e, nv)
        ue, inv = _unique_sorted(e)
        iu_, ju_ = np.divmod(ue, nv)
        spu = grid.span_u[iu_]
        coef = grid.line_u[spu[:, None] - p + np.arange(p + 1), ju_[:, None]]   # (E, p+1, 2, 4)
        t, r, rt, rx = power_roots(grid.power_u[iu_], coef, inv, grid.us[i], grid.us[i + 1],
                                   Z[i, j], h[isu])
        uv[isu] = np.column_stack([t, grid.vs[j]])
        xyz[isu] = r
        tan[isu] = _tangent(rt, rx)
    isv = ~isu
    if isv.any():
        e = eid[isv] - n_ue
        i, j = np.divmod(e, nv - 1)
        ue, inv = _unique_sorted(e)
        iv_, jv_ = np.divmod(ue, nv - 1)
        spv = grid.span_v[jv_]
        coef = grid.line_v[iv_[:, None], spv[:, None] - q + np.arange(q + 1)]
        t, r, rt, rx = power_roots(grid.power_v[jv_], coef, inv, grid.vs[j], grid.vs[j + 1],
                                   Z[i, j], h[isv])
        uv[isv] = np.column_stack([grid.us[i], t])
        xyz[isv] = r
        tan[isv] = _tangent(rx, rt)

    succ = -np.ones(n_c, dtype=np.int64)
    chord = np.zeros(n_c, dtype=np.int8)
    box = np.zeros((n_c, 4))

    def cross_id(edge, k):
        return off[edge] + k - k0[edge]

    # -- cells
    c00, c10, c11, c01 = Z[:-1, :-1], Z[1:, :-1], Z[1:, 1:], Z[:-1, 1:]
    lo = np.minimum(np.minimum(c00, c10), np.minimum(c11, c01)).ravel()
    hi = np.maximum(np.maximum(c00, c10), np.maximum(c11, c01)).ravel()
    ck0, ck1 = _ranges(lo, hi, heights)
    cell, cplane = _expand(ck0, ck1)
    if len(cell):
        ci, cj = np.divmod(cell, nv - 1)
        hh = heights[cplane]
        case = ((Z[ci, cj] > hh).astype(np.int64) | ((Z[ci + 1, cj] > hh) << 1)
                | ((Z[ci + 1, cj + 1] > hh) << 2) | ((Z[ci, cj + 1] > hh) << 3))
        centre = (grid.zc[ci, cj] > hh).astype(np.int64)
        edges = np.stack([ci * nv + cj,                          # e0: bottom (u-edge i, j)
                          n_ue + (ci + 1) * (nv - 1) + cj,        # e1: right (v-edge i+1, j)
                          ci * nv + cj + 1,                       # e2: top (u-edge i, j+1)
                          n_ue + ci * (nv - 1) + cj], axis=1)     # e3: left (v-edge i, j)
        rows = np.arange(len(cell))
        starts = []
        for s in (0, 1):
            se = _TABLE[case, centre, s]                          # (M, 2)
            has = se[:, 0] >= 0
            if not has.any():
                continue
            r_ = rows[has]
            a = cross_id(edges[r_, se[has, 0]], cplane[has])
            b = cross_id(edges[r_, se[has, 1]], cplane[has])
            succ[a] = b
            i_, j_ = ci[r_], cj[r_]
            box[a] = np.column_stack([grid.us[i_], grid.us[i_ + 1], grid.vs[j_], grid.vs[j_ + 1]])
            starts.append(np.full(len(cell), -1, dtype=np.int64))
            starts[-1][r_] = a
        # saddle cells: the start nodes of their two pieces
        saddles = np.column_stack(starts) if len(starts) == 2 else np.zeros((0, 2), np.int64)
        saddles = saddles[(saddles >= 0).all(axis=1)] if len(saddles) else saddles
    else:
        saddles = np.zeros((0, 2), dtype=np.int64)

    # -- walls along outer sides
    nodes_extra = _walls(grid, heights, succ, chord, cross_id, n_ue, nv)
    kind = np.zeros(n_c, dtype=np.int8)
    if nodes_extra is not None:
        w_plane, w_uv, w_xyz, w_succ, w_chord = nodes_extra
        plane = np.concatenate([plane, w_plane])
        uv = np.concatenate([uv, w_uv])
        xyz = np.concatenate([xyz, w_xyz])
        tan = np.concatenate([tan, np.zeros((len(w_plane), 2))])
        kind = np.concatenate([kind, np.full(len(w_plane), WALL, dtype=np.int8)])
        succ = np.concatenate([succ, w_succ])
        chord = np.concatenate([chord, w_chord])
        box = np.concatenate([box, np.zeros((len(w_plane), 4))])
    return PatchGraph(grid, plane, uv, xyz, tan, kind, succ, chord, box, saddles)


def _walls(grid: SliceGrid, heights, succ, chord, cross_id, n_ue, nv):
    """Wall nodes and segments of the outer sides (modifies succ / chord of
    the crossings that start or end a wall run)."""
    outer = np.array(grid.outer)
    if not outer.any():
        return None
    P, side = grid.perimeter, grid.perim_side
    n_p = len(P)
    step_outer = outer[side]                            # step n: P[n] -> P[n+1]
    node_outer = step_outer | np.roll(step_outer, 1)    # node n touches an outer step
    Z = grid.xyz[..., 2]
    zn = Z[P[:, 0], P[:, 1]]
    cnt = np.where(node_outer, np.searchsorted(heights, zn, side="left"), 0)   # planes below z
    woff = np.cumsum(cnt) - cnt
    n_c = len(succ)
    wnode, wplane = _expand(np.zeros(n_p, dtype=np.int64), cnt)
    n_w = len(wnode)
    w_succ = -np.ones(n_w, dtype=np.int64)
    w_chord = np.full(n_w, WALL, dtype=np.int8)

    def wid(n, k):
        return n_c + woff[n] + k

    steps = np.flatnonzero(step_outer)
    a, b = steps, (steps + 1) % n_p
    ca, cb = cnt[a], cnt[b]
    # grid edge of each step
    pa, pb = P[a], P[b]
    s = side[steps]
    ei = np.minimum(pa[:, 0], pb[:, 0])
    ej = np.minimum(pa[:, 1], pb[:, 1])
    edge = np.where((s == 0) | (s == 2), ei * nv + ej, n_ue + ei * (nv - 1) + ej)
    # both above: wall node -> wall node
    st, k = _expand(np.zeros(len(steps), dtype=np.int64), np.minimum(ca, cb))
    w_succ[wid(a[st], k) - n_c] = wid(b[st], k)
    # a above, b below: wall node -> crossing
    st, k = _expand(cb, ca)
    w_succ[wid(a[st], k) - n_c] = cross_id(edge[st], k)
    # a below, b above: crossing -> wall node
    st, k = _expand(ca, cb)
    x = cross_id(edge[st], k)
    succ[x] = wid(b[st], k)
    chord[x] = WALL
    nn = P[wnode]
    w_xyz = grid.xyz[nn[:, 0], nn[:, 1]].copy()
    w_xyz[:, 2] = heights[wplane]
    w_uv = np.column_stack([grid.us[nn[:, 0]], grid.vs[nn[:, 1]]])
    return wplane, w_uv, w_xyz, w_succ, w_chord
