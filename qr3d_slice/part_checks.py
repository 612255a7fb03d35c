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
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .bspline import BSplineSurface
from .bspline_numba import rational_derivatives, surface_derivatives
from .errors import QR3DError
from .part import Closed, CompositeSurface, Part, Slab, surface_patches
from .projection import closest_point

MAX_AT_DISTANCE_MM = 1.0
EDGE_TOL_FACTOR = 1e-6          # x the bounding-box diagonal of all control points
MAX_GRID = 400_000              # samples per patch for the area / normal checks
_ONE_COLUMN = np.array([0.0, 1.0])  # the knots of degree 0, one basis function: a curve as a net


# ---------------------------------------------------------------- sampling

def _breaks(knots: np.ndarray, p: int) -> np.ndarray:
    return np.unique(knots[p:len(knots) - p])


def _params(knots: np.ndarray, p: int, per_span: int) -> np.ndarray:
    """per_span samples in every knot span, both ends included."""
    br = _breaks(knots, p)
    t = np.linspace(0.0, 1.0, per_span + 1)[:-1]
    return np.append((br[:-1, None] + np.diff(br)[:, None] * t).ravel(), br[-1])


def _grid_params(s: BSplineSurface, per_span: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A knot-aligned grid of at most about MAX_GRID points."""
    nu = len(_breaks(s.knots_u, s.degree[0])) - 1
    nv = len(_breaks(s.knots_v, s.degree[1])) - 1
    k = per_span
    while k > 1 and (nu * k + 1) * (nv * k + 1) > MAX_GRID:
        k -= 1
    return _params(s.knots_u, s.degree[0], k), _params(s.knots_v, s.degree[1], k)


def _surface_label(name: str, surf, k: int) -> str:
    return f"surfaces.{name}.patches[{k}]" if isinstance(surf, CompositeSurface) else f"surfaces.{name}"


# ---------------------------------------------------------------- edges

@dataclass(eq=False)
class Edge:
    """One boundary curve of a patch: the parameter `fixed` (0 = u, 1 = v)
    held at `value`, the other running; `sign` is the direction in which the
    patch's boundary runs there, counter-clockwise in (u, v) so that
    r_u x r_v is on the left (like a mesh's half-edges)."""

    surf: BSplineSurface
    label: str                 # JSON path of the patch
    node: int                  # index of the patch in the shell graph
    composite: str | None      # the composite surface's name, if any
    fixed: int
    value: float
    sign: int
    samples: np.ndarray = None  # (m, 3)
    ts: np.ndarray = None       # running parameter of the samples

    @property
    def name(self) -> str:
        which = "u" if self.fixed == 0 else "v"
        return f"edge {which} = {self.value:g}"

    def uv(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        fixed = np.full_like(t, self.value)
        return (fixed, t) if self.fixed == 0 else (t, fixed)

    def derivs(self, t: np.ndarray):
        """Points, first and second derivatives along the running parameter,
        from the boundary curve's own control row (cheaper than the surface)."""
        # the compiled evaluator, on the row as a net of degree (p, 0): one column
        t = np.asarray(t, dtype=float)
        d = surface_derivatives(self.knots, _ONE_COLUMN, self.p, 0, self.row[:, None, :],
                                t, np.zeros_like(t), 2)
        c = rational_derivatives(d)[:, :, 0]                       # (N, 3, 3)
        return c[:, 0], c[:, 1], c[:, 2]

    def __post_init__(self):
        s = self.surf
        hom = s.homogeneous                                       # (nu, nv, 4)
        if self.fixed == 0:
            self.row = hom[0 if self.value == s.domain[0][0] else -1, :]
            self.p, self.knots = s.degree[1], s.knots_v
        else:
            self.row = hom[:, 0 if self.value == s.domain[1][0] else -1]
            self.p, self.knots = s.degree[0], s.knots_u

    def rng(self) -> tuple[float, float]:
        return self.surf.domain[1 - self.fixed]

    def project(self, pts: np.ndarray, tree: cKDTree, tol: float) -> tuple[np.ndarray, np.ndarray]:
        """(distance, t) from each point to this curve: nearest sample, then
        Newton for the points that can be within tol (the others keep the
        sample distance: it exceeds tol whatever the refinement).  Newton
        runs from the two nearest samples and keeps the nearer result: on a
        closed edge (a seam) the nearest sample of a point just before the
        end may be the start, from where Newton cannot cross the seam."""
        d0, idx2 = tree.query(pts, k=min(2, len(self.ts)))
        idx2 = idx2.reshape(len(pts), -1)
        d0 = d0.reshape(len(pts), -1)[:, 0]
        dist, t = d0.copy(), self.ts[idx2[:, 0]].copy()
        # the curve is within half an arc between samples of its nearest sample
        spacing = 1.5 * float(np.linalg.norm(np.diff(self.samples, axis=0), axis=1).max(initial=0.0))
        near = d0 <= tol + spacing
        if not near.any():
            return dist, t
        lo, hi = self.rng()
        for n_start, start in enumerate(idx2.T):
            tt = self.ts[start].copy()
            act = np.flatnonzero(near)
            for _ in range(30):
                if not len(act):
                    break
                r, r1, r2 = self.derivs(tt[act])
                e = r - pts[act]
                g = np.einsum("ij,ij->i", e, r1)
                h = np.einsum("ij,ij->i", r1, r1) + np.einsum("ij,ij->i", e, r2)
                h = np.where(h > 0, h, np.einsum("ij,ij->i", r1, r1) + 1e-300)
                step = np.clip(g / h, -0.1 * (hi - lo), 0.1 * (hi - lo))
                tt[act] = np.clip(tt[act] - step, lo, hi)
                act = act[np.abs(step) > 1e-12 * (hi - lo)]
            d = np.full(len(pts), np.inf)
            d[near] = np.linalg.norm(self.derivs(tt[near])[0] - pts[near], axis=1)
            better = near & ((d < dist) | (n_start == 0))
            dist[better], t[better] = d[better], tt[better]
        return dist, t

    def tangent(self, t: np.ndarray) -> np.ndarray:
        """Direction of travel along the oriented boundary."""
        return self.sign * self.derivs(t)[1]


def _patch_edges(s: BSplineSurface, label: str, node: int, composite: str | None,
                 tol: float) -> tuple[list[Edge], list[str]]:
    """The four boundary curves, less the poles (edges collapsed to a point)."""
    (u0, u1), (v0, v1) = s.domain
    cp = s.control_points
    rows = {(1, v0): cp[:, 0], (0, u1): cp[-1, :], (1, v1): cp[:, -1], (0, u0): cp[0, :]}
    signs = {(1, v0): +1, (0, u1): +1, (1, v1): -1, (0, u0): -1}
    edges, poles = [], []
    for (fixed, value), row in rows.items():
        e = Edge(s, label, node, composite, fixed, value, signs[(fixed, value)])
        # a clamped boundary curve is the B-spline of its control row: it is
        # a single point exactly when those control points coincide
        if np.max(np.linalg.norm(row - row[0], axis=1)) <= tol:
            poles.append(e.name)
            continue
        knots = s.knots_v if fixed == 0 else s.knots_u
        p = s.degree[1 - fixed]
        e.ts = _params(knots, p, 16)
        e.samples = e.derivs(e.ts)[0]
        edges.append(e)
    return edges, poles


class _EdgeIndex:
    """Pairwise "X lies on Y" distances, computed once per bbox-near pair."""

    def __init__(self, edges: list[Edge], tol: float):
        self.edges, self.tol = edges, tol
        self.trees = [cKDTree(e.samples) for e in edges]
        lo = np.array([e.samples.min(axis=0) for e in edges]) - tol
        hi = np.array([e.samples.max(axis=0) for e in edges]) + tol
        self.lo, self.hi = lo, hi
        self._cache: dict[tuple[int, int], tuple[float, np.ndarray]] = {}

    def near(self, i: int) -> list[int]:
        ok = np.all((self.lo[i] <= self.hi) & (self.hi[i] >= self.lo), axis=1)
        ok[i] = False
        return [int(j) for j in np.flatnonzero(ok)]

    def dist(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Distances of edge i's samples to curve j, and their parameters on j."""
        if (i, j) not in self._cache:
            self._cache[(i, j)] = self.edges[j].project(self.edges[i].samples, self.trees[j], self.tol)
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

def _all_points_diagonal(part: Part) -> float:
    pts = np.concatenate([p.control_points.reshape(-1, 3)
                          for s in part.surfaces.values() for p in surface_patches(s)])
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def check_closed(part: Part) -> None:
    file = str(part.path) if part.path else None
    diag = _all_points_diagonal(part)
    tol = EDGE_TOL_FACTOR * diag
    if diag <= 0:
        raise QR3DError(file, "surfaces", "all control points coincide: no solid")

    nodes: list[tuple[str, int, BSplineSurface, str]] = []
    edges: list[Edge] = []
    for name, s in part.surfaces.items():
        for k, patch in enumerate(surface_patches(s)):
            label = _surface_label(name, s, k)
            node = len(nodes)
            nodes.append((name, k, patch, label))
            es, _ = _patch_edges(patch, label, node, name if isinstance(s, CompositeSurface) else None, tol)
            edges.extend(es)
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
            links.append((e.node, edges[whole[0]].node, _opposite(ix, i, whole[0])))
            continue
        sup = [j for j in cands if ix.on(i, j)]
        if e.composite is not None and len(sup) == 1 and edges[sup[0]].composite != e.composite:
            parts_of.setdefault(sup[0], []).append(i)
            links.append((e.node, edges[sup[0]].node, _opposite(ix, i, sup[0])))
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
                 and edges[j].node != e.node
                 and np.count_nonzero(ix.dist(i, j)[0] <= tol) >= 2]
        covered = _coverage(ix, i, mates)
        if mates and covered.all():
            links.extend((e.node, edges[j].node, _opposite(ix, i, j)) for j in mates)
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
    covered = np.zeros(len(ix.edges[i].samples), dtype=bool)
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

    file = str(part.path) if part.path else None
    solid: Slab = part.solid
    surf = part.surfaces[solid.surface]
    polys = []
    # The format: the height-field rule holds for the surface as given; the
    # grooves of an embedded code, cut along a k that need not be vertical,
    # may overhang.  Only the code's own patch is exempt, and only from the
    # normal test: its boundary (and so its footprint) is the original's.
    q = part.qr
    grooved = (q.embedded.get("code_patch") if q is not None and q.embedded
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
    tol = EDGE_TOL_FACTOR * _all_points_diagonal(part)
    name = part.solid.surface
    edges: list[Edge] = []
    for k, patch in enumerate(surf.patches):
        edges += _patch_edges(patch, _surface_label(name, surf, k), k, name, tol)[0]
    ix = _EdgeIndex(edges, tol)
    outer, _ = _split_internal(ix, file)
    boundary = footprint.boundary
    for i in outer:
        e = edges[i]
        d = shapely.distance(shapely.points(e.samples[:, :2]), boundary)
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
    tu = _params(s.knots_u, s.degree[0], 16)
    tv = _params(s.knots_v, s.degree[1], 16)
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
    file = str(part.path) if part.path else None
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
