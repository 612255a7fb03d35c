"""Newton along a direction (the paper's eq. 1), compiled: one loop per point.

`newton_along(...)` is the iteration `projection.project_along` runs: solve
r(u, v) = Gamma - t k by Newton on the 3x3 system [r_u  r_v  k] (du, dv, dt)
= -(r - Gamma + t k), each point on its own until its residual is below tol.
Written over numpy arrays, the iteration spent most of its time on array
passes over the points still moving; compiled, a point's iterations run in
registers with its derivatives from `bspline_numba.point_derivatives`.

Per point and iteration:
- a singular system (a tangent vanishing at a pole) takes no step;
- an iterate that leaves the domain (beyond 1e-9 of its range) marks the
  point outside; it is clamped and iterates on, in case it comes back;
- a point stops when its residual is at most tol and its iterate is inside.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from .bspline_numba import BLOCK, binomials, point_derivatives, point_rational, scratch
from .jit import njit

__all__ = ["newton_along"]


@njit(parallel=True, nogil=True)
def _kernel(ku, kv, p, q, pw, rational, binom, gamma, k, lo, hi, tol, max_iter, uv, t, outside,
            point):
    n = gamma.shape[0]
    kx, ky, kz = k[0], k[1], k[2]
    eu = 1e-9 * (hi[0] - lo[0])
    ev = 1e-9 * (hi[1] - lo[1])
    nblocks = (n + BLOCK - 1) // BLOCK
    for blk in prange(nblocks):
        work = scratch(p, q, 1, 4)
        d = np.empty((2, 2, 4))
        dr = np.zeros((2, 2, 3))     # r, r_u, r_v at [0, 0], [1, 0], [0, 1]
        for i in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            u, v = uv[i, 0], uv[i, 1]
            ti = np.nan
            out = False
            for it in range(max_iter + 1):
                point_derivatives(ku, kv, p, q, pw, u, v, 1, work, d)
                if rational:
                    point_rational(d, binom, dr)
                else:
                    dr[:, :, :] = d[:, :, :3]
                r, ru, rv = dr[0, 0], dr[1, 0], dr[0, 1]
                if it == 0:      # t of the start: Gamma - r along k
                    ti = ((gamma[i, 0] - r[0]) * kx + (gamma[i, 1] - r[1]) * ky
                          + (gamma[i, 2] - r[2]) * kz)
                if it == max_iter:
                    break
                bx = -(r[0] - gamma[i, 0] + ti * kx)
                by = -(r[1] - gamma[i, 1] + ti * ky)
                bz = -(r[2] - gamma[i, 2] + ti * kz)
                res = math.sqrt(bx * bx + by * by + bz * bz)
                # Cramer's rule on the columns r_u, r_v, k
                c12x = rv[1] * kz - rv[2] * ky
                c12y = rv[2] * kx - rv[0] * kz
                c12z = rv[0] * ky - rv[1] * kx
                det = ru[0] * c12x + ru[1] * c12y + ru[2] * c12z
                s0 = (bx * c12x + by * c12y + bz * c12z) / det
                # x1 = c0 . (b x c2), x2 = c0 . (c1 x b)
                s1 = (ru[0] * (by * kz - bz * ky) + ru[1] * (bz * kx - bx * kz)
                      + ru[2] * (bx * ky - by * kx)) / det
                s2 = (ru[0] * (rv[1] * bz - rv[2] * by) + ru[1] * (rv[2] * bx - rv[0] * bz)
                      + ru[2] * (rv[0] * by - rv[1] * bx)) / det
                if not (math.isfinite(s0) and math.isfinite(s1) and math.isfinite(s2)):
                    s0 = s1 = s2 = 0.0
                nu_, nv_ = u + s0, v + s1
                out = (nu_ < lo[0] - eu or nv_ < lo[1] - ev
                       or nu_ > hi[0] + eu or nv_ > hi[1] + ev)
                if res <= tol and not out:
                    break
                u = min(max(nu_, lo[0]), hi[0])
                v = min(max(nv_, lo[1]), hi[1])
                ti += s2
            # every exit leaves r evaluated at the final (u, v)
            uv[i, 0], uv[i, 1] = u, v
            t[i] = ti
            outside[i] = out
            point[i, 0], point[i, 1], point[i, 2] = r[0], r[1], r[2]


_BINOM1 = binomials(2)


def newton_along(surf, gamma: np.ndarray, k: np.ndarray, uv: np.ndarray, tol: float,
                 max_iter: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(uv, t, outside, point) after Newton from uv (uv (N, 2) is not
    modified); point = r(uv), the surface point the iteration ended on."""
    (u0, u1), (v0, v1) = surf.domain
    p, q = surf.degree
    uv = np.array(uv, dtype=np.float64, order="C")
    t = np.empty(len(uv))
    outside = np.zeros(len(uv), dtype=np.bool_)
    point = np.empty((len(uv), 3))
    _kernel(np.ascontiguousarray(surf.knots_u, dtype=np.float64),
            np.ascontiguousarray(surf.knots_v, dtype=np.float64), p, q,
            np.ascontiguousarray(surf.homogeneous), surf.rational, _BINOM1,
            np.ascontiguousarray(gamma, dtype=np.float64),
            np.ascontiguousarray(k, dtype=np.float64), np.array([u0, v0]), np.array([u1, v1]),
            float(tol), int(max_iter), uv, t, outside, point)
    return uv, t, outside, point
