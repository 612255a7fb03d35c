"""Patch edges: the sides of B-spline patches as curves, the part format's
edge tolerance, and which edges meet which.

The part checks (is the shell closed, consistently oriented?) and the mesher
(stitch the patches watertight) ask the same questions of the same curves;
both take them from here.

Sides of a patch run counter-clockwise in (u, v), so that r_u x r_v is on
their left (like a mesh's half-edges):
  0: v = v0, u rising;  1: u = u1, v rising;  2: v = v1, u falling;  3: u = u0, v falling.
Parameters along a side are always given in rising order; `SIDE_SIGN` is
the direction in which the boundary runs there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .bspline import BSplineSurface, span_params
from .bspline_numba import rational_derivatives, surface_derivatives
from .errors import QR3DError

EDGE_TOL_FACTOR = 1e-6      # x the diagonal of all control points (the part format's rule)
SIDE_NAMES = ("v = {v0:g}", "u = {u1:g}", "v = {v1:g}", "u = {u0:g}")
SIDE_SIGN = (+1, +1, -1, -1)


def edge_tolerance(control_points) -> float:
    """The part format's edge tolerance: 1e-6 x the diagonal of the bounding
    box of all the given control points (an iterable of (..., 3) arrays)."""
    pts = np.concatenate([np.asarray(c, dtype=float).reshape(-1, 3) for c in control_points])
    return EDGE_TOL_FACTOR * float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def side_uv(surf: BSplineSurface, side: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of the running parameter t along a side (t in rising order)."""
    (u0, u1), (v0, v1) = surf.domain
    t = np.asarray(t, dtype=float)
    if side in (0, 2):
        return t, np.full_like(t, v0 if side == 0 else v1)
    return np.full_like(t, u1 if side == 1 else u0), t


def side_range(surf: BSplineSurface, side: int) -> tuple[float, float]:
    (u0, u1), (v0, v1) = surf.domain
    return (u0, u1) if side in (0, 2) else (v0, v1)


def side_knots(surf: BSplineSurface, side: int) -> tuple[np.ndarray, int]:
    """The knot vector and degree of the running parameter along a side."""
    return (surf.knots_u, surf.degree[0]) if side in (0, 2) else (surf.knots_v, surf.degree[1])


def side_control_row(surf: BSplineSurface, side: int) -> np.ndarray:
    """The control points of a side's boundary curve (a clamped surface's
    boundary is the B-spline of its outer control row), in rising order."""
    cp = surf.control_points
    return (cp[:, 0], cp[-1, :], cp[:, -1], cp[0, :])[side]


def side_is_pole(surf: BSplineSurface, side: int, tol: float) -> bool:
    """A side collapsed to a point: exactly when its control row's points coincide."""
    row = side_control_row(surf, side)
    return bool(np.max(np.linalg.norm(row - row[0], axis=1)) <= tol)


def side_name(surf: BSplineSurface, side: int) -> str:
    (u0, u1), (v0, v1) = surf.domain
    return "edge " + SIDE_NAMES[side].format(u0=u0, u1=u1, v0=v0, v1=v1)


# ---------------------------------------------------------------- edges as curves

_ONE_COLUMN = np.array([0.0, 1.0])  # the knots of degree 0, one basis function: a curve as a net


@dataclass(eq=False)
class Edge:
    """A side of a patch as a curve, with dense samples for matching.

    patch indexes the patch in its list (a solid's patches, a shell's
    nodes); label is the patch's JSON path; composite names the composite
    surface the patch belongs to, if any.  A pole (a side collapsed to a
    point) has no samples."""

    patch: int
    side: int
    surf: BSplineSurface
    label: str
    pole: bool
    composite: str | None = None
    ts: np.ndarray = None       # running parameter of the samples, rising
    pts: np.ndarray = None      # (m, 3) samples
    tree: cKDTree = None

    def __post_init__(self) -> None:
        # the boundary curve is the B-spline of the side's control row
        # (homogeneous: a rational surface's edge is rational)
        hom = self.surf.homogeneous
        row = (hom[:, 0], hom[-1, :], hom[:, -1], hom[0, :])[self.side]
        self._net = np.ascontiguousarray(row[:, None, :])
        self._knots, self._p = side_knots(self.surf, self.side)

    @property
    def name(self) -> str:
        return side_name(self.surf, self.side)

    def where(self) -> str:
        return f"{self.label}: {self.name}"

    def range(self) -> tuple[float, float]:
        return side_range(self.surf, self.side)

    def derivs(self, t: np.ndarray, order: int = 2) -> np.ndarray:
        """(N, order+1, 3): the point and derivatives along the running
        parameter, from the boundary curve alone (the compiled evaluator on
        the control row as a net of degree (p, 0))."""
        t = np.asarray(t, dtype=float)
        d = surface_derivatives(self._knots, _ONE_COLUMN, self._p, 0, self._net,
                                t, np.zeros_like(t), order)
        return rational_derivatives(d)[:, :, 0]

    def points(self, t: np.ndarray) -> np.ndarray:
        return self.derivs(t, 0)[:, 0]

    def tangent(self, t: np.ndarray) -> np.ndarray:
        """Direction of travel along the oriented (counter-clockwise) boundary."""
        return SIDE_SIGN[self.side] * self.derivs(t, 1)[:, 1]

    def project(self, pts: np.ndarray, starts: int = 3) -> tuple[np.ndarray, np.ndarray]:
        """(distance, t): nearest point of this curve (clamped to its range).

        Newton from the `starts` nearest samples, the best result kept: on a
        closed edge (a rim whose ends meet) the nearest sample may be the
        wrong end."""
        pts = np.atleast_2d(pts)
        k = min(starts, len(self.ts))
        _, idx = self.tree.query(pts, k=k)
        idx = idx.reshape(len(pts), k)
        d, t = self._newton(np.repeat(pts, k, axis=0), self.ts[idx.ravel()].copy())
        d, t = d.reshape(-1, k), t.reshape(-1, k)
        best = np.argmin(d, axis=1)
        rows = np.arange(len(pts))
        return d[rows, best], t[rows, best]

    def _newton(self, pts: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.range()
        span = hi - lo
        act = np.arange(len(t))
        for _ in range(40):
            d = self.derivs(t[act], 2)
            e = d[:, 0] - pts[act]
            g = np.einsum("ij,ij->i", e, d[:, 1])
            d11 = np.einsum("ij,ij->i", d[:, 1], d[:, 1])
            h = d11 + np.einsum("ij,ij->i", e, d[:, 2])
            h = np.where(h > 0, h, d11 + 1e-300)
            step = np.clip(g / h, -0.05 * span, 0.05 * span)
            new = np.clip(t[act] - step, lo, hi)
            moved = np.abs(new - t[act]) > 1e-14 * span
            t[act] = new
            act = act[moved]
            if not len(act):
                break
        return np.linalg.norm(self.points(t) - pts, axis=1), t

    def chord(self) -> float:
        """The longest distance between neighbouring samples."""
        return float(np.linalg.norm(np.diff(self.pts, axis=0), axis=1).max(initial=0.0))

    def on(self, other: "Edge", tol: float) -> np.ndarray:
        """Which samples of this edge lie within tol of curve `other`.  Only
        samples within tol + other's longest sample chord of one of its
        samples can: the others are not projected."""
        d, _ = other.tree.query(self.pts, distance_upper_bound=tol + other.chord())
        cand = np.flatnonzero(np.isfinite(d))
        out = np.zeros(len(self.pts), dtype=bool)
        if len(cand):
            out[cand] = other.project(self.pts[cand])[0] <= tol
        return out


def patch_edges(patches: Sequence, tol: float, *, per_span: int = 12,
                composite: Sequence[str | None] | None = None) -> list[Edge]:
    """The four sides of every patch (objects with .surf and .label), poles
    included (flagged, without samples), sampled per_span times a knot span."""
    edges = []
    for k, pt in enumerate(patches):
        s = pt.surf
        for side in range(4):
            e = Edge(k, side, s, pt.label, side_is_pole(s, side, tol),
                     None if composite is None else composite[k])
            if not e.pole:
                knots, p = side_knots(s, side)
                e.ts = span_params(knots, p, per_span)
                e.pts = e.points(e.ts)
                e.tree = cKDTree(e.pts)
            edges.append(e)
    return edges


def _extent(pts: np.ndarray) -> float:
    return float(np.ptp(pts, axis=0).max()) if len(pts) >= 2 else 0.0


@dataclass
class EdgeTopology:
    """Which patch edges meet which (partners), and the rest (outer)."""

    edges: list[Edge]
    partners: dict[int, list[int]]
    outer: list[int]            # non-pole edges without partners
    groups: list[list[int]]     # connected sets of partner edges


def edge_topology(patches: Sequence, tol: float, *, file: str | None = None) -> EdgeTopology:
    """Match patch edges geometrically within the part format's tolerance."""
    edges = patch_edges(patches, tol)
    live = [i for i, e in enumerate(edges) if not e.pole]
    lo = {i: edges[i].pts.min(axis=0) - tol for i in live}
    hi = {i: edges[i].pts.max(axis=0) + tol for i in live}
    on: dict[tuple[int, int], np.ndarray] = {}
    partners: dict[int, list[int]] = {i: [] for i in live}
    for a_pos, i in enumerate(live):
        for j in live[a_pos + 1:]:
            if np.any(lo[i] > hi[j]) or np.any(lo[j] > hi[i]):
                continue
            dij = edges[i].on(edges[j], tol)
            dji = edges[j].on(edges[i], tol)
            # partners share a piece of curve, not only an end point (a closed
            # edge's two ends are one point)
            if _extent(edges[i].pts[dij]) > 10 * tol or _extent(edges[j].pts[dji]) > 10 * tol:
                partners[i].append(j)
                partners[j].append(i)
                on[(i, j)], on[(j, i)] = dij, dji
    outer = [i for i in live if not partners[i]]
    # every sample of an edge with partners must lie on one of them
    for i in live:
        if not partners[i]:
            continue
        covered = np.zeros(len(edges[i].ts), dtype=bool)
        for j in partners[i]:
            covered |= on[(i, j)]
        if not covered.all():
            k = int(np.argmin(covered))
            p = edges[i].pts[k]
            main = max(partners[i], key=lambda j: int(on[(i, j)].sum()))
            raise QR3DError(file, edges[i].label,
                            f"its {edges[i].name} meets {edges[main].where()} only in"
                            f" part: a gap near ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}); the"
                            " surfaces must meet edge to edge")
    # connected groups of partners
    n = len(edges)
    rows = [i for i in partners for j in partners[i]]
    cols = [j for i in partners for j in partners[i]]
    groups: list[list[int]] = []
    if rows:
        g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        members: dict[int, list[int]] = {}
        for i in live:
            if partners[i]:
                members.setdefault(int(lab[i]), []).append(i)
        groups = list(members.values())
    return EdgeTopology(edges, partners, outer, groups)
