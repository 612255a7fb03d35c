"""Geometric rules of the part format, checked with the B-spline core.

* slab: the surface lies strictly above base_z, is a height field over its
  footprint and has r_u x r_v pointing up;
* closed: every boundary edge meets exactly one other whole edge (composite
  surfaces: their outer boundary; a neighbour's edge may meet several patch
  edges), the shell is one piece, consistently oriented, and r_u x r_v points
  out of it (positive signed volume);
* qr.at.point lies within 1 mm of its surface (and is projected onto it).

Everything is sampled on knot-aligned parameter grids (every knot a grid
line) and refined with Newton where a distance must be exact to the
tolerance.  Errors name the surface by its JSON path.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .bspline import BSplineSurface, knot_breaks, span_params
from .errors import QR3DError
from .model import Closed, CompositeSurface, Part, Patch, Slab, surface_patches
from .projection import closest_point
from .topology import Edge, edge_tolerance, patch_edges

MAX_AT_DISTANCE_MM = 1.0
EDGE_SAMPLES = 16               # samples per knot span along a patch edge
MAX_GRID = 400_000              # samples per patch for the area / normal checks


# ---------------------------------------------------------------- sampling

def _grid_params(s: BSplineSurface, per_span: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A knot-aligned grid of at most about MAX_GRID points."""
    nu = len(knot_breaks(s.knots_u, s.degree[0])) - 1
    nv = len(knot_breaks(s.knots_v, s.degree[1])) - 1
    k = per_span
    while k > 1 and (nu * k + 1) * (nv * k + 1) > MAX_GRID:
        k -= 1
    return span_params(s.knots_u, s.degree[0], k), span_params(s.knots_v, s.degree[1], k)


def _surface_label(name: str, surf, k: int) -> str:
    return f"surfaces.{name}.patches[{k}]" if isinstance(surf, CompositeSurface) else f"surfaces.{name}"


# ---------------------------------------------------------------- edges

def _live_edges(patches: list[Patch], composite: list[str | None], tol: float) -> list[Edge]:
    """The patches' boundary curves, less the poles (edges collapsed to a point)."""
    return [e for e in patch_edges(patches, tol, per_span=EDGE_SAMPLES, composite=composite)
            if not e.pole]


class _EdgeIndex:
    """Pairwise "X lies on Y" distances, computed once per bbox-near pair."""

    def __init__(self, edges: list[Edge], tol: float):
        self.edges, self.tol = edges, tol
        self.lo = np.array([e.pts.min(axis=0) for e in edges]) - tol
        self.hi = np.array([e.pts.max(axis=0) for e in edges]) + tol
        self._cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def near(self, i: int) -> list[int]:
        ok = np.all((self.lo[i] <= self.hi) & (self.hi[i] >= self.lo), axis=1)
        ok[i] = False
        return [int(j) for j in np.flatnonzero(ok)]

    def dist(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Distances of edge i's samples to curve j, and their parameters on j:
        exact (Newton) where they can be within tol, the nearest sample's
        beyond (it exceeds tol whatever the refinement)."""
        if (i, j) not in self._cache:
            a, b = self.edges[i], self.edges[j]
            d0, idx = b.tree.query(a.pts)
            dist, t = d0.copy(), b.ts[idx].copy()
            # the curve is within half an arc between samples of its nearest sample
            near = d0 <= self.tol + 1.5 * b.chord()
            if near.any():
                dist[near], t[near] = b.project(a.pts[near])
            self._cache[(i, j)] = dist, t
        return self._cache[(i, j)]

    def on(self, i: int, j: int) -> bool:
        return bool(self.dist(i, j)[0].max() <= self.tol)


def _opposite(ix: _EdgeIndex, i: int, j: int) -> bool:
    """True when edges i and j run in opposite directions where they meet
    (consistent orientation); judged at the sample of i on j with the
    longest tangents (away from poles and ends)."""
    ei, ej = ix.edges[i], ix.edges[j]
    dist, tj = ix.dist(i, j)
    ti = ei.tangent(ei.ts)
    tt = ej.tangent(tj)
    weight = np.linalg.norm(ti, axis=1) * np.linalg.norm(tt, axis=1)
    weight[dist > ix.tol] = -1.0
    k = int(np.argmax(weight))
    return bool(np.dot(ti[k], tt[k]) < 0)


# ---------------------------------------------------------------- closed

def _edge_tol(part: Part) -> float:
    return edge_tolerance(p.control_points for s in part.surfaces.values()
                          for p in surface_patches(s))


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def check_closed(part: Part) -> None:
    file = part.file
    tol = _edge_tol(part)
    if tol <= 0:
        raise QR3DError(file, "surfaces", "all control points coincide: no solid")

    nodes: list[tuple[str, int, BSplineSurface, str]] = []
    patches: list[Patch] = []
    composite: list[str | None] = []
    for si, (name, s) in enumerate(part.surfaces.items()):
        for k, patch in enumerate(surface_patches(s)):
            label = _surface_label(name, s, k)
            nodes.append((name, k, patch, label))
            patches.append(Patch(patch, si, k, label))
            composite.append(name if isinstance(s, CompositeSurface) else None)
    edges = _live_edges(patches, composite, tol)
    if not edges:
        raise QR3DError(file, "surfaces", "every edge is collapsed to a point: no solid")
    ix = _EdgeIndex(edges, tol)

    def fail(e: Edge, msg: str) -> QR3DError:
        return QR3DError(file, e.label, f"its {e.name}: {msg}")

    # 1. inside a composite surface, patch edges covered by other patches of
    #    the same surface are internal; the rest is the surface's outer boundary
    outer, links = _split_internal(ix, file)

    # 2. every outer edge meets exactly one other whole edge, or (a composite's
    #    patch edge) lies on one edge that its sibling patch edges cover
    outer_set = set(outer)
    parts_of: dict[int, list[int]] = {}
    matched: dict[int, int] = {}
    unmatched: list[tuple[int, list[int]]] = []
    for i in outer:
        e = edges[i]
        cands = [j for j in ix.near(i) if j in outer_set]
        whole = [j for j in cands if ix.on(i, j) and ix.on(j, i)]
        if len(whole) > 1:
            others = ", ".join(f"{edges[j].label} {edges[j].name}" for j in whole[:3])
            raise fail(e, f"meets more than one other edge ({others}): not one shell")
        if whole:
            matched[i] = whole[0]
            links.append((e.patch, edges[whole[0]].patch, _opposite(ix, i, whole[0])))
            continue
        sup = [j for j in cands if ix.on(i, j)]
        if e.composite is not None and len(sup) == 1 and edges[sup[0]].composite != e.composite:
            parts_of.setdefault(sup[0], []).append(i)
            links.append((e.patch, edges[sup[0]].patch, _opposite(ix, i, sup[0])))
            continue
        unmatched.append((i, cands))
    for i, cands in unmatched:
        if i not in parts_of:
            raise fail(edges[i], _no_match_message(ix, i, cands, tol))
    for j, subs in parts_of.items():
        e = edges[j]
        if j in matched:
            raise fail(e, "meets a whole edge and also patch edges: a T-junction")
        if len({edges[i].composite for i in subs}) > 1:
            raise fail(e, "meets patch edges of more than one composite surface: a T-junction")
        covered = _coverage(ix, j, subs)
        if not covered.all():
            gap = float(max(min(ix.dist(j, i)[0][k] for i in subs) for k in np.flatnonzero(~covered)))
            raise fail(e, f"only part of it meets surfaces.{edges[subs[0]].composite}'s patch edges"
                       f" (a gap of up to {_fmt(gap)} mm): the solid is not closed there")

    # 3. one shell, consistently oriented, r_u x r_v outward
    _check_orientation(part, file, nodes, links)


def _split_internal(ix: _EdgeIndex, file) -> tuple[list[int], list[tuple[int, int, bool]]]:
    """(outer edge indices, links between patches) of the composite surfaces.

    A patch edge covered by sibling patches of its composite surface is
    internal; one met by no sibling is on the surface's outer boundary; one
    met only in part is an error.  A sibling counts only where it shares more
    than one sample (patches touching at a corner do not meet along an edge).
    """
    edges, tol = ix.edges, ix.tol
    outer: list[int] = []
    links: list[tuple[int, int, bool]] = []     # (node a, node b, consistently oriented?)
    for i, e in enumerate(edges):
        if e.composite is None:
            outer.append(i)
            continue
        mates = [j for j in ix.near(i) if edges[j].composite == e.composite
                 and edges[j].patch != e.patch
                 and np.count_nonzero(ix.dist(i, j)[0] <= tol) >= 2]
        covered = _coverage(ix, i, mates)
        if mates and covered.all():
            links.extend((e.patch, edges[j].patch, _opposite(ix, i, j)) for j in mates)
        elif mates:
            gap = max(min(ix.dist(i, j)[0][k] for j in mates) for k in np.flatnonzero(~covered))
            raise QR3DError(file, e.label, f"its {e.name}: the patches of this composite surface"
                            f" meet here only in part (a gap of up to {_fmt(gap)} mm); patches"
                            " must meet edge to edge along knot lines")
        else:
            outer.append(i)
    return outer, links


def _coverage(ix: _EdgeIndex, i: int, others: list[int]) -> np.ndarray:
    """Which samples of edge i lie within tol of at least one of the others."""
    covered = np.zeros(len(ix.edges[i].pts), dtype=bool)
    for j in others:
        covered |= ix.dist(i, j)[0] <= ix.tol
    return covered


def _no_match_message(ix: _EdgeIndex, i: int, cands: list[int], tol: float) -> str:
    msg = (f"meets no other whole edge within {_fmt(tol)} mm (1e-6 x the diagonal of all"
           " control points): the solid is not closed there")
    best = None
    for j in cands:
        d = max(ix.dist(i, j)[0].max(), ix.dist(j, i)[0].max())
        if best is None or d < best[0]:
            best = (d, j)
    if best is not None:
        ej = ix.edges[best[1]]
        msg += f"; nearest is {ej.label} {ej.name}, up to {_fmt(best[0])} mm away"
    return msg


def _check_orientation(part: Part, file, nodes, links) -> None:
    n = len(nodes)
    adj: list[list[tuple[int, bool]]] = [[] for _ in range(n)]
    for a, b, consistent in links:
        adj[a].append((b, consistent))
        adj[b].append((a, consistent))
    color = [0] * n
    shells = 0
    for root in range(n):
        if color[root]:
            continue
        shells += 1
        if shells > 1:
            raise QR3DError(file, nodes[root][3], f"does not touch the shell of {nodes[0][3]}:"
                            " a closed solid is one shell")
        color[root] = 1
        stack = [root]
        while stack:
            a = stack.pop()
            for b, consistent in adj[a]:
                want = color[a] if consistent else -color[a]
                if color[b] == 0:
                    color[b] = want
                    stack.append(b)
                elif color[b] != want:
                    raise QR3DError(file, nodes[b][3], "the shell cannot be oriented"
                                    " consistently (it is one-sided, like a Moebius strip)")
    vols = np.array([_signed_volume(patch, _centre(nodes)) for _, _, patch, _ in nodes])
    total = float(np.dot(color, vols))
    scale = float(np.abs(vols).sum()) or 1.0
    if abs(total) <= 1e-9 * scale:
        raise QR3DError(file, "surfaces", "the shell encloses no volume")
    outward = 1 if total > 0 else -1
    wrong = [nodes[k][3] for k in range(n) if color[k] != outward]
    if wrong and len(wrong) < n:
        raise QR3DError(file, wrong[0], "r_u x r_v points into the solid (its orientation"
                        " disagrees with its neighbours'; reverse its u or v direction)"
                        + (f"; also {', '.join(wrong[1:4])}" if len(wrong) > 1 else ""))
    if wrong:
        raise QR3DError(file, "surfaces", "r_u x r_v points into the solid on every surface"
                        f" (signed volume {total:.4g} mm^3 < 0); reverse u or v of every surface")


def _centre(nodes) -> np.ndarray:
    pts = np.concatenate([patch.control_points.reshape(-1, 3) for _, _, patch, _ in nodes])
    return 0.5 * (pts.min(axis=0) + pts.max(axis=0))


def _signed_volume(s: BSplineSurface, origin: np.ndarray) -> float:
    """(1/6) sum a.(b x c) over a grid tessellation oriented like r_u x r_v
    (the divergence theorem; origin near the centre keeps cancellation small)."""
    us, vs = _grid_params(s)
    g = s.grid(us, vs) - origin
    a, b, c, d = g[:-1, :-1], g[1:, :-1], g[1:, 1:], g[:-1, 1:]
    return float((np.einsum("ijk,ijk->", a, np.cross(b, c)) +
                  np.einsum("ijk,ijk->", a, np.cross(c, d))) / 6.0)


# ---------------------------------------------------------------- slab

def check_slab(part: Part) -> None:
    from shapely.geometry import Polygon
    from shapely.validation import explain_validity

    file = part.file
    solid: Slab = part.solid
    surf = part.surfaces[solid.surface]
    polys = []
    # The format: the height-field rule holds for the surface as given; the
    # grooves of an embedded code, cut along a k that need not be vertical,
    # may overhang.  Only the code's own patch is exempt, and only from the
    # normal test: its boundary (and so its footprint) is the original's.
    q = part.qr
    grooved = (q.embedded.code_patch if q is not None and q.embedded is not None
               and q.surface == solid.surface and isinstance(surf, CompositeSurface) else None)
    for k, s in enumerate(surface_patches(surf)):
        label = _surface_label(solid.surface, surf, k)
        _check_above(s, solid.base_z, file, label)
        if k != grooved:
            _check_up(s, file, label)
        ring = _footprint_ring(s)
        poly = Polygon(ring)
        if not poly.is_valid or poly.area <= 0:
            why = explain_validity(poly) if not poly.is_valid else "zero area"
            raise QR3DError(file, label, "not a height field: its projection onto the XY"
                            f" plane is not one-to-one (footprint boundary: {why})")
        if _signed_area(ring) < 0:
            raise QR3DError(file, label, "r_u x r_v points down: the surface is flipped"
                            " (reverse its u or v direction)")
        polys.append((label, poly))
    if len(polys) > 1:
        from shapely.ops import unary_union
        total = sum(p.area for _, p in polys)
        footprint = unary_union([p for _, p in polys])
        union = footprint.area
        _check_slab_composite(part, surf, footprint, file)
        if total - union > 1e-6 * total:
            # name a pair that overlaps
            for a in range(len(polys)):
                for b in range(a + 1, len(polys)):
                    if polys[a][1].intersection(polys[b][1]).area > 1e-6 * total:
                        raise QR3DError(file, polys[b][0], f"overlaps {polys[a][0]} in XY:"
                                        " not a height field")
            raise QR3DError(file, f"surfaces.{solid.surface}", "the patches overlap in XY:"
                            " not a height field")


def _check_slab_composite(part: Part, surf: CompositeSurface, footprint, file) -> None:
    """The patches of a slab's composite surface meet edge to edge: every
    patch edge meets its siblings or lies on the outer boundary of the footprint."""
    import shapely
    tol = _edge_tol(part)
    name = part.solid.surface
    patches = [Patch(patch, 0, k, _surface_label(name, surf, k)) for k, patch in enumerate(surf.patches)]
    ix = _EdgeIndex(_live_edges(patches, [name] * len(patches), tol), tol)
    outer, _ = _split_internal(ix, file)
    boundary = footprint.boundary
    for i in outer:
        e = ix.edges[i]
        d = shapely.distance(shapely.points(e.pts[:, :2]), boundary)
        if d.max() > max(tol, 1e-9):
            raise QR3DError(file, e.label, f"its {e.name} meets no neighbouring patch (it lies"
                            f" up to {_fmt(float(d.max()))} mm inside the footprint): the patches"
                            " must meet edge to edge")


def _check_above(s: BSplineSurface, z0: float, file, label: str) -> None:
    # convex hull property (positive weights): control points above -> surface above
    if s.control_points[..., 2].min() > z0:
        return
    us, vs = _grid_params(s)
    z = s.grid(us, vs)[..., 2]
    i, j = np.unravel_index(int(np.argmin(z)), z.shape)
    u, v = float(us[i]), float(vs[j])
    zmin = float(z[i, j])
    if zmin > z0:
        u, v, zmin = _min_z(s, u, v)
    if zmin <= z0:
        raise QR3DError(file, label, f"must lie strictly above solid.base_z = {z0:g}: it"
                        f" reaches z = {zmin:.4g} at (u, v) = ({u:.4g}, {v:.4g})")


def _min_z(s: BSplineSurface, u: float, v: float) -> tuple[float, float, float]:
    """Local minimum of z from a grid sample (the grid may miss a dip)."""
    from scipy.optimize import minimize
    (u0, u1), (v0, v1) = s.domain

    def f(x):
        d = s.derivatives(x[0], x[1], order=1)[0]
        return d[0, 0, 2], np.array([d[1, 0, 2], d[0, 1, 2]])

    res = minimize(f, [u, v], jac=True, method="L-BFGS-B", bounds=[(u0, u1), (v0, v1)])
    return float(res.x[0]), float(res.x[1]), float(min(res.fun, f([u, v])[0]))


def _check_up(s: BSplineSurface, file, label: str) -> None:
    """r_u x r_v must not point down anywhere it is non-zero."""
    us, vs = _grid_params(s)
    d = s.grid_derivatives(us, vs, order=1)
    ru, rv = d[:, :, 1, 0], d[:, :, 0, 1]
    n = np.cross(ru, rv)
    size = np.linalg.norm(ru, axis=2) * np.linalg.norm(rv, axis=2)
    nn = np.linalg.norm(n, axis=2)
    # where r_u x r_v (nearly) vanishes its direction means nothing (poles, disc corners)
    live = nn > 1e-8 * np.maximum(size, 1e-300)
    cos = np.where(live, n[..., 2] / np.where(nn > 0, nn, 1.0), 0.0)
    down = live & (cos < -1e-6)
    if not down.any():
        return
    i, j = np.argwhere(down)[0]
    at = f"(u, v) = ({us[i]:.4g}, {vs[j]:.4g})"
    if np.count_nonzero(down) > 0.5 * np.count_nonzero(live):
        raise QR3DError(file, label, f"r_u x r_v points down (into the solid), e.g. at {at}:"
                        " the surface is flipped (reverse its u or v direction)")
    raise QR3DError(file, label, f"not a height field: r_u x r_v points down at {at}"
                    " (the surface folds over or has a vertical wall)")


def _footprint_ring(s: BSplineSurface) -> np.ndarray:
    """XY of the boundary, counter-clockwise in (u, v), near-duplicates removed."""
    (u0, u1), (v0, v1) = s.domain
    tu = span_params(s.knots_u, s.degree[0], EDGE_SAMPLES)
    tv = span_params(s.knots_v, s.degree[1], EDGE_SAMPLES)
    u = np.concatenate([tu, np.full(len(tv), u1), tu[::-1], np.full(len(tv), u0)])
    v = np.concatenate([np.full(len(tu), v0), tv, np.full(len(tu), v1), tv[::-1]])
    xy = s.evaluate(u, v)[:, :2]
    keep = np.ones(len(xy), dtype=bool)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    keep[1:] = step > 1e-9 * max(float(np.ptp(xy, axis=0).max()), 1e-300)
    return xy[keep]


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


# ---------------------------------------------------------------- qr.at

def resolve_qr_at(part: Part) -> Part:
    """Project qr.at.point onto its surface (within 1 mm) and record the centre."""
    qr = part.qr
    if qr is None or qr.at.point is None:
        return part
    file = part.file
    surf = part.surfaces[qr.surface]
    best = None
    for k, s in enumerate(surface_patches(surf)):
        res = closest_point(s, np.array([qr.at.point]))
        if best is None or res.distance[0] < best[0]:
            best = (float(res.distance[0]), k, tuple(float(x) for x in res.uv[0]))
    dist, k, uv = best
    # Once embedded, `at` names the centre on the surface before grooving:
    # the groove under it may be deeper than the 1 mm allowed to a click.
    if dist > MAX_AT_DISTANCE_MM and qr.embedded is None:
        raise QR3DError(file, "qr.at.point", f"is {dist:.3g} mm from surface {qr.surface!r};"
                        f" at most {MAX_AT_DISTANCE_MM:g} mm")
    return dataclasses.replace(part, qr=dataclasses.replace(qr, center_uv=uv, center_patch=k))


# ---------------------------------------------------------------- entry

def check_part(part: Part) -> Part:
    """Run the geometric rules; returns the part with qr.at resolved."""
    if isinstance(part.solid, Slab):
        check_slab(part)
    elif isinstance(part.solid, Closed):
        check_closed(part)
    return resolve_qr_at(part)
