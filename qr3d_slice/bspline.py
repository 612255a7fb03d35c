"""Tensor-product B-spline and NURBS surfaces: the geometric core.

A surface of degree (p, q) over clamped knot vectors U, V with an
nu x nv control net.  Rational surfaces are held in homogeneous form
(w*P, w) so that evaluation, knot insertion and splitting are the plain
polynomial algorithms applied to 4-D points (The NURBS Book, ch. 2-5).

Everything is vectorised over parameter arrays: the basis functions of N
points are an (N, p+1) array; loops run only over the degree (<= 5).
Scattered evaluation, the inner step of every Newton projection, runs in a
compiled kernel instead (`bspline_numba`), with these functions as its
reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from math import factorial

import numpy as np

from .bspline_numba import rational_derivatives, surface_derivatives


# --------------------------------------------------------------------------
# 1-D basis functions
# --------------------------------------------------------------------------

def find_span(knots: np.ndarray, p: int, u: np.ndarray) -> np.ndarray:
    """Index i with knots[i] <= u < knots[i+1], the last span for u at the end."""
    n = len(knots) - p - 2  # index of the last basis function
    span = np.searchsorted(knots, u, side="right") - 1
    return np.clip(span, p, n)


def basis_derivatives(knots: np.ndarray, p: int, u: np.ndarray, span: np.ndarray,
                      nd: int) -> np.ndarray:
    """Non-zero basis functions and derivatives: (N, nd+1, p+1).

    [:, k, r] is the k-th derivative of N_{span-p+r, p} at u (A2.3 of The
    NURBS Book, vectorised over the points).  Derivatives above p are zero.
    """
    u = np.asarray(u, dtype=float)
    n_pts = u.shape[0]
    ndu = np.zeros((n_pts, p + 1, p + 1))
    ndu[:, 0, 0] = 1.0
    left = np.zeros((n_pts, p + 1))
    right = np.zeros((n_pts, p + 1))
    for j in range(1, p + 1):
        left[:, j] = u - knots[span + 1 - j]
        right[:, j] = knots[span + j] - u
        saved = np.zeros(n_pts)
        for r in range(j):
            ndu[:, j, r] = right[:, r + 1] + left[:, j - r]  # knot differences
            temp = ndu[:, r, j - 1] / ndu[:, j, r]
            ndu[:, r, j] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        ndu[:, j, j] = saved

    ders = np.zeros((n_pts, nd + 1, p + 1))
    ders[:, 0, :] = ndu[:, :, p]
    top = min(nd, p)
    for r in range(p + 1):
        a = np.zeros((2, n_pts, p + 1))
        a[0, :, 0] = 1.0
        s1, s2 = 0, 1
        for k in range(1, top + 1):
            d = np.zeros(n_pts)
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, :, 0] = a[s1, :, 0] / ndu[:, pk + 1, rk]
                d += a[s2, :, 0] * ndu[:, rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, :, j] = (a[s1, :, j] - a[s1, :, j - 1]) / ndu[:, pk + 1, rk + j]
                d += a[s2, :, j] * ndu[:, rk + j, pk]
            if r <= pk:
                a[s2, :, k] = -a[s1, :, k - 1] / ndu[:, pk + 1, r]
                d += a[s2, :, k] * ndu[:, r, pk]
            ders[:, k, r] = d
            s1, s2 = s2, s1
    for k in range(1, top + 1):
        ders[:, k, :] *= factorial(p) / factorial(p - k)
    return ders


def basis_matrix(knots: np.ndarray, p: int, u: np.ndarray, nd: int = 0) -> np.ndarray:
    """Dense (nd+1, len(u), n_basis) matrix of basis functions and derivatives.

    For tensor grids: r(us, vs) = B_u @ P @ B_v^T runs on BLAS.
    """
    u = np.atleast_1d(np.asarray(u, dtype=float))
    span = find_span(knots, p, u)
    ders = basis_derivatives(knots, p, u, span, nd)
    n_basis = len(knots) - p - 1
    out = np.zeros((nd + 1, len(u), n_basis))
    cols = span[:, None] - p + np.arange(p + 1)
    rows = np.arange(len(u))[:, None]
    for k in range(nd + 1):
        out[k, rows, cols] = ders[:, k, :]
    return out


# --------------------------------------------------------------------------
# Knot refinement (Boehm / A5.4), over any trailing dimensions
# --------------------------------------------------------------------------

def refine_knots(knots: np.ndarray, p: int, ctrl: np.ndarray,
                 new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Insert the sorted knots `new` into a curve; ctrl is (n+1, ...).

    Exact: the refined curve is the same curve.  Vectorised over ctrl's
    trailing axes, so one call refines every row of a surface's net.
    """
    new = np.sort(np.asarray(new, dtype=float))
    if new.size == 0:
        return knots.copy(), ctrl.copy()
    n = ctrl.shape[0] - 1
    m = n + p + 1
    r = new.size - 1
    a = int(find_span(knots, p, new[:1])[0])
    b = int(find_span(knots, p, new[-1:])[0]) + 1
    q = np.empty((n + r + 2,) + ctrl.shape[1:])
    ubar = np.empty(m + r + 2)
    q[: a - p + 1] = ctrl[: a - p + 1]
    q[b + r: n + r + 2] = ctrl[b - 1: n + 1]
    ubar[: a + 1] = knots[: a + 1]
    ubar[b + p + r + 1:] = knots[b + p:]
    i, k = b + p - 1, b + p + r
    for j in range(r, -1, -1):
        while new[j] <= knots[i] and i > a:
            q[k - p - 1] = ctrl[i - p - 1]
            ubar[k] = knots[i]
            k -= 1
            i -= 1
        q[k - p - 1] = q[k - p]
        for l in range(1, p + 1):
            ind = k - p + l
            alfa = ubar[k + l] - new[j]
            if alfa == 0.0:
                q[ind - 1] = q[ind]
            else:
                alfa /= ubar[k + l] - knots[i - p + l]
                q[ind - 1] = alfa * q[ind - 1] + (1.0 - alfa) * q[ind]
        ubar[k] = new[j]
        k -= 1
    return ubar, q


def _multiplicity(knots: np.ndarray, t: float) -> int:
    return int(np.count_nonzero(knots == t))


# --------------------------------------------------------------------------
# The surface
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class BSplineSurface:
    """r(u, v) = sum_ij N_i,p(u) N_j,q(v) w_ij P_ij / sum_ij N_i,p N_j,q w_ij.

    Row i of the control net goes with the i-th u basis function, column j
    with the j-th v basis function (the part format's convention).
    """

    degree: tuple[int, int]
    knots_u: np.ndarray
    knots_v: np.ndarray
    control_points: np.ndarray
    weights: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "degree", (int(self.degree[0]), int(self.degree[1])))
        object.__setattr__(self, "knots_u", np.asarray(self.knots_u, dtype=float))
        object.__setattr__(self, "knots_v", np.asarray(self.knots_v, dtype=float))
        object.__setattr__(self, "control_points",
                           np.asarray(self.control_points, dtype=float))
        if self.weights is not None:
            object.__setattr__(self, "weights", np.asarray(self.weights, dtype=float))
        p, q = self.degree
        nu, nv = self.control_points.shape[:2]
        if self.control_points.shape != (nu, nv, 3):
            raise ValueError("control_points must be (nu, nv, 3)")
        if len(self.knots_u) != nu + p + 1 or len(self.knots_v) != nv + q + 1:
            raise ValueError("knot vector lengths do not match the net")
        if self.weights is not None and self.weights.shape != (nu, nv):
            raise ValueError("weights must be (nu, nv)")

    # -- construction -----------------------------------------------------
    @classmethod
    def from_homogeneous(cls, degree, knots_u, knots_v, pw: np.ndarray,
                         rational: bool) -> "BSplineSurface":
        if rational:
            w = pw[..., 3]
            return cls(degree, knots_u, knots_v, pw[..., :3] / w[..., None], w.copy())
        return cls(degree, knots_u, knots_v, pw[..., :3].copy(), None)

    @cached_property
    def homogeneous(self) -> np.ndarray:
        """(nu, nv, 4) net of w*P, w (w = 1 for a plain B-spline)."""
        w = self.weights if self.weights is not None else np.ones(self.shape)
        return np.concatenate([self.control_points * w[..., None], w[..., None]], axis=-1)

    @property
    def rational(self) -> bool:
        return self.weights is not None

    @property
    def shape(self) -> tuple[int, int]:
        return self.control_points.shape[0], self.control_points.shape[1]

    @property
    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        p, q = self.degree
        return ((float(self.knots_u[p]), float(self.knots_u[-p - 1])),
                (float(self.knots_v[q]), float(self.knots_v[-q - 1])))

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Box of the control net (contains the surface: convex hull property)."""
        pts = self.control_points.reshape(-1, 3)
        return pts.min(axis=0), pts.max(axis=0)

    # -- evaluation -------------------------------------------------------
    def derivatives(self, u, v, order: int = 1) -> np.ndarray:
        """(N, order+1, order+1, 3): [:, k, l] = d^(k+l) r / du^k dv^l.

        Scattered points go through a compiled per-point kernel
        (`bspline_numba`); `basis_derivatives` below is its numpy twin and
        the reference the tests hold it to.
        """
        u = np.atleast_1d(np.asarray(u, dtype=float)).ravel()
        v = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
        u, v = np.broadcast_arrays(u, v)
        p, q = self.degree
        skl = surface_derivatives(self.knots_u, self.knots_v, p, q, self.homogeneous, u, v, order)
        return rational_derivatives(skl) if self.rational else skl[..., :3]

    def evaluate(self, u, v) -> np.ndarray:
        """Points r(u, v) at scattered parameters: (N, 3)."""
        return self.derivatives(u, v, order=0)[:, 0, 0]

    def grid_derivatives(self, us, vs, order: int = 1) -> np.ndarray:
        """(len(us), len(vs), order+1, order+1, 3) on the tensor grid us x vs."""
        p, q = self.degree
        bu = basis_matrix(self.knots_u, p, us, order)   # (d+1, Mu, nu)
        bv = basis_matrix(self.knots_v, q, vs, order)   # (d+1, Mv, nv)
        skl = np.einsum("kia,abd,ljb->ijkld", bu, self.homogeneous, bv, optimize=True)
        if not self.rational:
            return skl[..., :3]
        sh = skl.shape
        flat = rational_derivatives(skl.reshape(-1, *sh[2:]))
        return flat.reshape(sh[0], sh[1], order + 1, order + 1, 3)

    def grid(self, us, vs) -> np.ndarray:
        """Points on the tensor grid us x vs: (len(us), len(vs), 3)."""
        return self.grid_derivatives(us, vs, order=0)[:, :, 0, 0]

    def normals(self, u, v) -> np.ndarray:
        """Unit normals r_u x r_v; the limit normal where a tangent vanishes.

        At a pole (an edge collapsed to a point, as at the centre of a disc)
        r_u x r_v is zero; the normal there is the limit from inside the
        domain, taken a hair (1e-7 of the range) towards the domain centre.
        The error is of that order, far below anything geometric here.
        """
        u = np.atleast_1d(np.asarray(u, dtype=float)).ravel()
        v = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
        u, v = np.broadcast_arrays(u, v)
        d = self.derivatives(u, v, order=1)
        n = np.cross(d[:, 1, 0], d[:, 0, 1])
        length = np.linalg.norm(n, axis=1)
        bad = length <= 1e-10 * self.scale * self.scale
        if bad.any():
            (u0, u1), (v0, v1) = self.domain
            eps = 1e-7
            ub = u[bad] + eps * (u1 - u0) * np.sign(0.5 * (u0 + u1) - u[bad])
            vb = v[bad] + eps * (v1 - v0) * np.sign(0.5 * (v0 + v1) - v[bad])
            db = self.derivatives(ub, vb, order=1)
            n[bad] = np.cross(db[:, 1, 0], db[:, 0, 1])
            length = np.linalg.norm(n, axis=1)
        return n / np.where(length > 0, length, 1.0)[:, None]

    @cached_property
    def scale(self) -> float:
        lo, hi = self.bbox
        return float(max(np.linalg.norm(hi - lo), 1e-12))

    # -- refinement and splitting -----------------------------------------
    def insert_knots(self, u=(), v=()) -> "BSplineSurface":
        """Exact knot refinement: many knots at once in u and in v."""
        p, q = self.degree
        pw = self.homogeneous
        ku, kv = self.knots_u, self.knots_v
        if len(u):
            ku, pw = refine_knots(ku, p, pw, np.asarray(u, dtype=float))
        if len(v):
            kv, pwt = refine_knots(kv, q, np.swapaxes(pw, 0, 1), np.asarray(v, dtype=float))
            pw = np.swapaxes(pwt, 0, 1)
        return BSplineSurface.from_homogeneous(self.degree, ku, kv, pw, self.rational)

    def elevated(self, p: int, q: int) -> "BSplineSurface":
        """The same surface at degrees (max(p, own), max(q, own)), exactly
        (up to round-off): elevate_degree in each direction, homogeneous."""
        pw, (ku, kv) = self.homogeneous, (self.knots_u, self.knots_v)
        (p0, q0) = self.degree
        p, q = max(p, p0), max(q, q0)
        if p > p0:
            ku, pw = elevate_degree(ku, p0, pw, p)
        if q > q0:
            kv, pwt = elevate_degree(kv, q0, np.swapaxes(pw, 0, 1), q)
            pw = np.swapaxes(pwt, 0, 1)
        return BSplineSurface.from_homogeneous((p, q), ku, kv, pw, self.rational)

    def split(self, u=(), v=()) -> list[list["BSplineSurface"]]:
        """Split at interior parameters: patches[i][j], i along u, j along v.

        Each cut knot is raised to multiplicity p, so neighbouring patches
        share their boundary control points: they meet exactly, C0 at least
        and with the original continuity geometrically.
        """
        (u0, u1), (v0, v1) = self.domain
        us = sorted({float(t) for t in u if u0 < t < u1})
        vs = sorted({float(t) for t in v if v0 < t < v1})
        p, q = self.degree
        add_u = [t for t in us for _ in range(p - _multiplicity(self.knots_u, t))]
        add_v = [t for t in vs for _ in range(q - _multiplicity(self.knots_v, t))]
        ref = self.insert_knots(add_u, add_v)
        pw = ref.homogeneous
        cuts_u = _cut_slices(ref.knots_u, p, us)
        cuts_v = _cut_slices(ref.knots_v, q, vs)
        patches = []
        for (ku, su) in cuts_u:
            row = []
            for (kv, sv) in cuts_v:
                row.append(BSplineSurface.from_homogeneous(
                    self.degree, ku, kv, pw[su, sv], self.rational))
            patches.append(row)
        return patches

    def transformed(self, matrix: np.ndarray) -> "BSplineSurface":
        """Image under an affine map (4x4): exact for NURBS, weights kept."""
        m = np.asarray(matrix, dtype=float)
        pts = self.control_points @ m[:3, :3].T + m[:3, 3]
        return BSplineSurface(self.degree, self.knots_u, self.knots_v, pts, self.weights)

    def with_control_points(self, pts: np.ndarray) -> "BSplineSurface":
        return BSplineSurface(self.degree, self.knots_u, self.knots_v, pts, self.weights)

    def to_dict(self) -> dict:
        return {
            "degree": list(self.degree),
            "knots_u": self.knots_u.tolist(),
            "knots_v": self.knots_v.tolist(),
            "control_points": self.control_points.tolist(),
            "weights": None if self.weights is None else self.weights.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "BSplineSurface":
        w = d.get("weights")
        return cls(tuple(d["degree"]), np.array(d["knots_u"], float), np.array(d["knots_v"], float),
                   np.array(d["control_points"], float), None if w is None else np.array(w, float))


def _cut_slices(knots: np.ndarray, p: int, cuts: list[float]):
    """(knot vector, control slice) per piece between cut parameters.

    A cut t has multiplicity p at indices k..k+p-1: the left piece keeps
    knots[:k+p] + [t] and control points [:k], the right [t] + knots[k:]
    and control points [k-1:] (the shared boundary row).
    """
    pieces = []
    start_knot, start_ctrl = 0, 0
    for t in cuts:
        k = int(np.searchsorted(knots, t, side="left"))
        pieces.append((np.concatenate([[knots[start_knot]] if start_knot else [],
                                       knots[start_knot:k + p], [t]])[:],
                       slice(start_ctrl, k)))
        start_knot, start_ctrl = k, k - 1
    pieces.append((np.concatenate([[knots[start_knot]] if start_knot else [], knots[start_knot:]]),
                   slice(start_ctrl, None)))
    return pieces


def local_basis(surf: BSplineSurface, u: np.ndarray, v: np.ndarray, order: int):
    """The non-zero basis functions at scattered (u, v) and where they sit in
    the net: bu (N, order+1, p+1), bv (N, order+1, q+1), row indices iu
    (N, p+1), column indices iv (N, q+1) (numpy; `bspline_numba` is the
    compiled per-point twin)."""
    p, q = surf.degree
    su, sv = find_span(surf.knots_u, p, u), find_span(surf.knots_v, q, v)
    bu = basis_derivatives(surf.knots_u, p, u, su, order)
    bv = basis_derivatives(surf.knots_v, q, v, sv, order)
    return bu, bv, su[:, None] - p + np.arange(p + 1), sv[:, None] - q + np.arange(q + 1)


def basis_rows(surf: BSplineSurface, u, v, order: int = 0):
    """Sparse (N, nu*nv) matrices of the surface's (rational) basis R_ij at
    scattered (u, v), and with order=1 also dR/du and dR/dv.

    For a scalar field on the net, f(u, v) = R @ f_ij: the embedding's
    groove depth D(u, v) = sum R_ij d_ij is one sparse product per step.
    """
    from scipy.sparse import csr_matrix

    u = np.atleast_1d(np.asarray(u, float))
    v = np.atleast_1d(np.asarray(v, float))
    p, q = surf.degree
    nu, nv = surf.shape
    bu, bv, iu, iv = local_basis(surf, u, v, order)
    cols = (iu[:, :, None] * nv + iv[:, None, :]).reshape(len(u), -1)
    w = (surf.weights if surf.rational else np.ones(surf.shape))[iu[:, :, None], iv[:, None, :]]
    n00 = np.einsum("na,nb->nab", bu[:, 0], bv[:, 0]) * w
    big_w = n00.sum(axis=(1, 2))
    mats = [n00 / big_w[:, None, None]]
    if order >= 1:
        for nu_k, nv_k in ((bu[:, 1], bv[:, 0]), (bu[:, 0], bv[:, 1])):
            nd = np.einsum("na,nb->nab", nu_k, nv_k) * w
            wd = nd.sum(axis=(1, 2))
            mats.append((nd - mats[0] * wd[:, None, None]) / big_w[:, None, None])
    # each row's (p+1)(q+1) columns are distinct and ascending: CSR as it is
    indptr = np.arange(len(u) + 1) * ((p + 1) * (q + 1))
    out = [csr_matrix((m.reshape(-1), cols.reshape(-1), indptr), shape=(len(u), nu * nv))
           for m in mats]
    for m in out:
        m.has_sorted_indices = True
    return out[0] if order == 0 else tuple(out)


def elevate_degree(knots: np.ndarray, p: int, ctrl: np.ndarray, new_p: int):
    """(knots, ctrl) of the same spline over its domain at degree new_p >= p:
    every inner knot's multiplicity rises by new_p - p (the continuity stays),
    the ends are clamped, and the
    new control points solve the interpolation at the new Greville abscissae,
    which is exact because the old spline lies in the new spline space
    (Schoenberg-Whitney holds at Greville points).  ctrl: (n, ...)."""
    a, b = knots[p], knots[len(knots) - p - 1]
    br, mult = np.unique(knots, return_counts=True)
    inner = (br > a) & (br < b)
    # clamped at the domain's ends, whatever the old ends were (an unclamped
    # net from a periodic surface): the same spline over the domain
    new_knots = np.concatenate([np.full(new_p + 1, a), np.repeat(br[inner], mult[inner] + new_p - p),
                                np.full(new_p + 1, b)])
    g = greville(new_knots, new_p)
    g[-1] = new_knots[-1]                       # inside the domain's last span
    old = basis_matrix(knots, p, g)[0]
    new = basis_matrix(new_knots, new_p, g)[0]
    flat = ctrl.reshape(ctrl.shape[0], -1)
    out = np.linalg.solve(new, old @ flat)
    return new_knots, out.reshape((new.shape[1],) + ctrl.shape[1:])


def knot_breaks(knots: np.ndarray, p: int) -> np.ndarray:
    """The distinct knot values of the domain: where the spans of a clamped
    degree-p knot vector begin and end."""
    return np.unique(knots[p:len(knots) - p])


def span_params(knots: np.ndarray, p: int, per_span: int) -> np.ndarray:
    """per_span equal steps in every knot span, both domain ends included
    (every knot a sample: a knot-aligned grid line)."""
    br = knot_breaks(knots, p)
    t = np.linspace(0.0, 1.0, per_span + 1)[:-1]
    return np.append((br[:-1, None] + np.diff(br)[:, None] * t).ravel(), br[-1])


def greville(knots: np.ndarray, p: int) -> np.ndarray:
    """Greville abscissae: the parameter each control point sits over."""
    n = len(knots) - p - 1
    idx = np.arange(n)[:, None] + np.arange(1, p + 1)
    return knots[idx].mean(axis=1)
