"""Scattered surface derivatives, compiled with numba: the hot path of Newton.

`surface_derivatives(ku, kv, p, q, pw, u, v, order)` computes per point
what `bspline.local_basis` and a gather of the net do with numpy: the
non-zero basis functions and their derivatives in u and in v (A2.3 of The
NURBS Book), then the (p+1) x (q+1) control points they weigh, contracted
first along u and then along v.  In numpy that is some thirty array passes
over small (N, p+1) slices and an (N, p+1, q+1, 4) gather; compiled, a point
is one pass over its 16 control points and 4 short basis rows.  The
projections (Newton steps of eq. 1) evaluate millions of such points, and
this makes them several times faster (see bench/bench_bspline.py).

The numpy `basis_derivatives` stays the reference: tests hold the two to
1e-12.  Points run in parallel over the cores in blocks (each block has its
own scratch arrays), and the result does not depend on the split.  The
kernel is compiled on first use and cached on disk (see `jit`).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .jit import njit

__all__ = ["surface_derivatives", "rational_derivatives", "point_derivatives",
           "point_rational", "binomials", "scratch", "BLOCK"]

BLOCK = 512           # points per parallel block (one set of scratch arrays)

_jit = njit(nogil=True)


@_jit
def _span(knots, p, n, u):
    """Largest i in [p, n] with knots[i] <= u (n: the last basis function):
    `bspline.find_span` for one parameter."""
    lo, hi = p, n
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if knots[mid] <= u:
            lo = mid
        else:
            hi = mid - 1
    return lo


@_jit
def _basis(knots, p, u, span, nd, ndu, left, right, a, ders):
    """ders[k, r] = k-th derivative of N_{span-p+r, p}(u), k <= nd (A2.3)."""
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = u - knots[span + 1 - j]
        right[j] = knots[span + j] - u
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for r in range(p + 1):
        ders[0, r] = ndu[r, p]
    for k in range(1, nd + 1):
        for r in range(p + 1):
            ders[k, r] = 0.0
    top = min(nd, p)
    for r in range(p + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, top + 1):
            d = 0.0
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    f = float(p)
    for k in range(1, top + 1):
        for r in range(p + 1):
            ders[k, r] *= f
        f *= p - k


@_jit
def scratch(p, q, order, dim):
    """Work arrays of one thread for `point_derivatives`."""
    pp = max(p, q) + 1
    return (np.empty((pp, pp)), np.empty(pp), np.empty(pp), np.empty((2, pp)),
            np.empty((order + 1, p + 1)), np.empty((order + 1, q + 1)),
            np.empty((order + 1, q + 1, dim)))


@_jit
def point_derivatives(ku, kv, p, q, pw, u, v, order, work, out):
    """out[k, l] = d^(k+l)/du^k dv^l of the net pw at (u, v), k, l <= order."""
    ndu, left, right, a, bu, bv, tmp = work
    nu, nv, dim = pw.shape
    su = _span(ku, p, nu - 1, u)
    sv = _span(kv, q, nv - 1, v)
    _basis(ku, p, u, su, order, ndu, left, right, a, bu)
    _basis(kv, q, v, sv, order, ndu, left, right, a, bv)
    # along u: tmp[k, b] = sum_a bu[k, a] P[su-p+a, sv-q+b]
    for k in range(order + 1):
        for b in range(q + 1):
            for d in range(dim):
                tmp[k, b, d] = 0.0
        for ia in range(p + 1):
            w = bu[k, ia]
            row = su - p + ia
            for b in range(q + 1):
                col = sv - q + b
                for d in range(dim):
                    tmp[k, b, d] += w * pw[row, col, d]
    # along v: out[k, l] = sum_b bv[l, b] tmp[k, b]
    for k in range(order + 1):
        for l in range(order + 1):
            for d in range(dim):
                s = 0.0
                for b in range(q + 1):
                    s += bv[l, b] * tmp[k, b, d]
                out[k, l, d] = s


@njit(parallel=True, nogil=True)
def _kernel(ku, kv, p, q, pw, u, v, order, out):
    n = u.shape[0]
    nblocks = (n + BLOCK - 1) // BLOCK
    for blk in prange(nblocks):
        work = scratch(p, q, order, pw.shape[2])
        for i in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            point_derivatives(ku, kv, p, q, pw, u[i], v[i], order, work, out[i])


def surface_derivatives(ku: np.ndarray, kv: np.ndarray, p: int, q: int, pw: np.ndarray,
                        u: np.ndarray, v: np.ndarray, order: int) -> np.ndarray:
    """(N, order+1, order+1, dim): [:, k, l] = d^(k+l)/du^k dv^l of the
    tensor-product spline with control net pw (nu, nv, dim) at (u_i, v_i)."""
    u = np.ascontiguousarray(u, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    pw = np.ascontiguousarray(pw, dtype=np.float64)
    out = np.empty((u.shape[0], order + 1, order + 1, pw.shape[2]))
    _kernel(np.ascontiguousarray(ku, dtype=np.float64), np.ascontiguousarray(kv, dtype=np.float64),
            int(p), int(q), pw, u, v, int(order), out)
    return out


@_jit
def point_rational(skl, binom, out):
    """out[k, l] = d^(k+l)/du^k dv^l of x / w from skl[k, l] = those of
    (x, w), for k + l < len(skl) (A4.4 of The NURBS Book; binom[a, b] =
    a choose b).  Entries above that order are left as they are."""
    d1 = skl.shape[0]
    w00 = skl[0, 0, 3]
    for k in range(d1):
        for l in range(d1 - k):
            for c in range(3):
                s = skl[k, l, c]
                for j in range(1, l + 1):
                    s -= binom[l, j] * skl[0, j, 3] * out[k, l - j, c]
                for ii in range(1, k + 1):
                    s -= binom[k, ii] * skl[ii, 0, 3] * out[k - ii, l, c]
                    for j in range(1, l + 1):
                        s -= binom[k, ii] * binom[l, j] * skl[ii, j, 3] * out[k - ii, l - j, c]
                out[k, l, c] = s / w00


@njit(parallel=True, nogil=True)
def _rational_kernel(skl, binom, out):
    for i in prange(skl.shape[0]):
        point_rational(skl[i], binom, out[i])


def binomials(n: int) -> np.ndarray:
    """binom[a, b] = a choose b for a, b < n."""
    from math import comb

    return np.array([[comb(a, b) for b in range(n)] for a in range(n)], dtype=np.float64)


def rational_derivatives(skl: np.ndarray) -> np.ndarray:
    """Derivatives of x/w from those of (x, w), (N, d+1, d+1, 4) -> (N, d+1, d+1, 3):
    [:, k, l] for k + l <= d, zero above."""
    skl = np.ascontiguousarray(skl, dtype=np.float64)
    out = np.zeros(skl.shape[:3] + (3,))
    _rational_kernel(skl, binomials(skl.shape[1]), out)
    return out
