"""Point projection onto B-spline surfaces.

Two problems, both Newton iterations vectorised over many points:

* closest point:  min |r(u, v) - P|  (the paper's "click" on the surface);
* along a direction, the paper's eq. (1):  r(u, v) = Gamma - t k.

Both start from the nearest sample of a knot-aligned grid (a KD-tree), so a
point far from the initial guess still converges to the right sheet, and
both report failure explicitly instead of returning a wrong point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .bspline import BSplineSurface, span_params
from .projection_numba import newton_along


class ProjectionError(ValueError):
    """Some points do not project; `indices` says which."""

    def __init__(self, message: str, indices: np.ndarray):
        super().__init__(message)
        self.indices = indices


@dataclass(frozen=True)
class ClosestResult:
    uv: np.ndarray        # (N, 2)
    point: np.ndarray     # (N, 3)
    distance: np.ndarray  # (N,)


@dataclass(frozen=True)
class AlongResult:
    uv: np.ndarray        # (N, 2)
    t: np.ndarray         # (N,)   r(uv) = gamma - t k
    point: np.ndarray     # (N, 3)


def sample_params(surf: BSplineSurface, per_span: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Parameters of a knot-aligned grid: per_span samples in every knot span."""
    p, q = surf.degree
    return span_params(surf.knots_u, p, per_span), span_params(surf.knots_v, q, per_span)


def _start(surf: BSplineSurface, keys: np.ndarray, plane: np.ndarray | None = None,
           per_span: int = 6, nth: int = 0):
    """Nearest sample of a knot-aligned grid, as a Newton start (the nth
    nearest with nth > 0); with `plane` (3x2) nearest as seen in that plane.

    Samples where r_u x r_v vanishes (poles) are left out: Newton cannot
    leave a point where one tangent is zero, and a pole's neighbour in the
    grid is as near.  The grid and its KD-tree are kept on the surface: an
    embedding projects onto the same surface many times.
    """
    key = ("start", per_span, None if plane is None else plane.tobytes())
    if key not in surf._cache:
        us, vs = sample_params(surf, per_span)
        d = surf.grid_derivatives(us, vs, order=1)
        grid = d[:, :, 0, 0].reshape(-1, 3)
        area = np.linalg.norm(np.cross(d[:, :, 1, 0], d[:, :, 0, 1]), axis=2).ravel()
        keep = np.flatnonzero(area > 1e-9 * surf.scale ** 2)
        if keep.size == 0:
            keep = np.arange(grid.shape[0])
        if plane is not None:
            grid = grid @ plane
        surf._cache[key] = (us, vs, keep, cKDTree(grid[keep]))
    us, vs, keep, tree = surf._cache[key]
    _, idx = tree.query(keys, k=nth + 1)
    if nth:
        idx = idx[:, nth]
    iu, iv = np.divmod(keep[idx], len(vs))
    return np.column_stack([us[iu], vs[iv]])


def _clamp(uv: np.ndarray, surf: BSplineSurface) -> np.ndarray:
    (u0, u1), (v0, v1) = surf.domain
    return np.column_stack([np.clip(uv[:, 0], u0, u1), np.clip(uv[:, 1], v0, v1)])


def closest_point(surf: BSplineSurface, points, uv0=None, *, tol: float = 1e-12,
                  max_iter: int = 50) -> ClosestResult:
    """Nearest surface point to each point (Newton on the distance gradient).

    Parameters that reach the domain's edge stay there and the iteration
    continues along the edge (the minimum of a point beyond the boundary is
    on the boundary curve).  Without uv0, a result that stopped on the
    domain's edge is tried again from the next-nearest samples (up to four)
    and the nearest kept: beside a seam the nearest sample may lie across
    it, where Newton stops at the domain's edge.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if uv0 is None:
        best = closest_point(surf, pts, _start(surf, pts), tol=tol, max_iter=max_iter)
        (u0, u1), (v0, v1) = surf.domain
        for nth in range(1, 4):
            # Only a result on the domain's edge can be a seam's false stop.
            uv = best.uv
            edge = np.flatnonzero((uv[:, 0] <= u0) | (uv[:, 0] >= u1) |
                                  (uv[:, 1] <= v0) | (uv[:, 1] >= v1))
            if edge.size == 0:
                break
            r = closest_point(surf, pts[edge], _start(surf, pts[edge], nth=nth),
                              tol=tol, max_iter=max_iter)
            take = r.distance < best.distance[edge]
            better = edge[take]
            best.uv[better], best.point[better] = r.uv[take], r.point[take]
            best.distance[better] = r.distance[take]
        return best
    uv = np.array(uv0, dtype=float).reshape(-1, 2)
    (u0, u1), (v0, v1) = surf.domain
    lo, hi = np.array([u0, v0]), np.array([u1, v1])
    span = hi - lo
    for _ in range(max_iter):
        d = surf.derivatives(uv[:, 0], uv[:, 1], order=2)
        r, ru, rv = d[:, 0, 0], d[:, 1, 0], d[:, 0, 1]
        ruu, ruv, rvv = d[:, 2, 0], d[:, 1, 1], d[:, 0, 2]
        e = r - pts
        g = np.column_stack([np.einsum("ij,ij->i", e, ru), np.einsum("ij,ij->i", e, rv)])
        h = np.empty((len(pts), 2, 2))
        h[:, 0, 0] = np.einsum("ij,ij->i", ru, ru) + np.einsum("ij,ij->i", e, ruu)
        h[:, 1, 1] = np.einsum("ij,ij->i", rv, rv) + np.einsum("ij,ij->i", e, rvv)
        h[:, 0, 1] = h[:, 1, 0] = np.einsum("ij,ij->i", ru, rv) + np.einsum("ij,ij->i", e, ruv)
        # Active set: a parameter at its bound whose gradient pushes outward is frozen.
        at_lo, at_hi = uv <= lo, uv >= hi
        frozen = (at_lo & (g > 0)) | (at_hi & (g < 0))
        step = _solve_masked(h, g, frozen)
        # Gauss-Newton fallback where the Hessian is not positive (far points).
        bad = ~np.isfinite(step).all(axis=1) | (np.einsum("ij,ij->i", step, g) < 0)
        if bad.any():
            jtj = np.empty((bad.sum(), 2, 2))
            jtj[:, 0, 0] = np.einsum("ij,ij->i", ru[bad], ru[bad])
            jtj[:, 1, 1] = np.einsum("ij,ij->i", rv[bad], rv[bad])
            jtj[:, 0, 1] = jtj[:, 1, 0] = np.einsum("ij,ij->i", ru[bad], rv[bad])
            step[bad] = _solve_masked(jtj, g[bad], frozen[bad])
        step = np.nan_to_num(step)
        # Limit a step to a quarter of the domain: Newton from a grid start
        # never needs more, and it keeps wild steps from jumping sheets.
        step = np.clip(step, -0.25 * span, 0.25 * span)
        uv = np.clip(uv - step, lo, hi)
        if np.all(np.abs(step) <= tol * span):
            break
    p = surf.evaluate(uv[:, 0], uv[:, 1])
    return ClosestResult(uv, p, np.linalg.norm(p - pts, axis=1))


def _solve_masked(h: np.ndarray, g: np.ndarray, frozen: np.ndarray) -> np.ndarray:
    """Solve h s = g per point with frozen components held at s = 0."""
    h = h.copy()
    g = np.where(frozen, 0.0, g)
    for k in (0, 1):
        f = frozen[:, k]
        h[f, k, :] = 0.0
        h[f, :, k] = 0.0
        h[f, k, k] = 1.0
    det = h[:, 0, 0] * h[:, 1, 1] - h[:, 0, 1] * h[:, 1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s0 = (h[:, 1, 1] * g[:, 0] - h[:, 0, 1] * g[:, 1]) / det
        s1 = (h[:, 0, 0] * g[:, 1] - h[:, 1, 0] * g[:, 0]) / det
    return np.column_stack([s0, s1])


def project_along(surf: BSplineSurface, gamma, k, uv0=None, *, tol: float = 1e-10,
                  max_iter: int = 40, strict: bool = True, retry: bool = True) -> AlongResult:
    """Solve r(u, v) = Gamma_i - t_i k for every Gamma_i (the paper's eq. 1).

    Newton on the 3x3 system [r_u  r_v  k] (du, dv, dt) = -(r - Gamma + t k),
    started from uv0 or the nearest sample of the surface seen along k.  A
    point that fails is tried again from its next-nearest samples (a start
    across a seam walks off the domain).  Raises ProjectionError naming the
    points whose line misses the surface (the converged parameter would lie
    outside the domain) or do not converge; with strict=False those points
    get NaN instead; retry=False skips the retries (for points expected to
    miss, such as samples beyond a patch).
    """
    gamma = np.atleast_2d(np.asarray(gamma, dtype=float))
    k = np.asarray(k, dtype=float)
    k = k / np.linalg.norm(k)
    # An orthonormal pair spanning the plane normal to k: the view along k.
    a = np.array([1.0, 0.0, 0.0]) if abs(k[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(k, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(k, e1)
    plane = np.column_stack([e1, e2])
    if uv0 is None:
        uv = _start(surf, gamma @ plane, plane)
    else:
        uv = np.array(uv0, dtype=float).reshape(-1, 2).copy()
    uv, t, p, failed = _newton_along(surf, gamma, k, uv, tol, max_iter)
    for nth in range(1 if uv0 is not None else 2, 4 if retry else 0):
        if not failed.any():
            break
        idx = np.flatnonzero(failed)
        uv_r, t_r, p_r, f_r = _newton_along(surf, gamma[idx], k, _start(
            surf, gamma[idx] @ plane, plane, nth=nth - 1), tol, max_iter)
        ok = idx[~f_r]
        uv[ok], t[ok], p[ok], failed[ok] = uv_r[~f_r], t_r[~f_r], p_r[~f_r], False
    if failed.any() and not strict:
        uv[failed], t[failed], p[failed] = np.nan, np.nan, np.nan
    elif failed.any():
        idx = np.flatnonzero(failed)
        resid = np.linalg.norm(p[idx[0]] - gamma[idx[0]] + t[idx[0]] * k)
        raise ProjectionError(
            f"{idx.size} point(s) do not project onto the surface along k "
            f"(first: #{idx[0]}, residual {resid:.3g} mm)", idx)
    return AlongResult(uv, t, p)


def _newton_along(surf, gamma, k, uv, tol, max_iter):
    """Newton for eq. (1) from uv (compiled, `projection_numba`): (uv, t,
    point, failed)."""
    uv, t, outside, p = newton_along(surf, gamma, k, uv, tol, max_iter)
    resid = np.linalg.norm(p - gamma + t[:, None] * k, axis=1)
    failed = (resid > max(1e3 * tol, 1e-9 * surf.scale)) | outside
    return uv, t, p, failed
