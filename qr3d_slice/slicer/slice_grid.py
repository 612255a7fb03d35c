"""The slicing grid of one B-spline patch, and the roots of z(u, v) = h on its lines.

Everything here is plane-independent and done once per patch (`make_grid`
-> SliceGrid), except the last step, the roots, which the marching asks for
per batch of planes (`power_roots`):

* a parameter grid aligned to the knots: every knot is a grid line, every
  span gets at least `min_per_span` intervals (more where the surface bends,
  by tessellate.adaptive_params at the grid tolerance), the outer sides of a
  slab are refined so that their chords are within chord_tol of the boundary
  curve (the wall's section is that curve), and the critical points of z
  (peaks, pits, saddles, extrema along the sides) that the grid would
  misrepresent by more than half the chord tolerance become grid lines, so
  no small cap or hole of a plane falls between the nodes;
* z and x, y on the grid, z at the cell centres (for saddles);
* the homogeneous control values of every grid line and of its cross
  derivative, and per grid interval the matrix to a local power basis, so
  that the surface along a grid edge is one polynomial (a rational one for
  NURBS): crossing points are exact 1-D roots and come with r_u and r_v;
* those roots: a grid edge crosses plane h where exactly one end has z > h;
  the root of w(t) (z(t) - h) (a polynomial, also for NURBS) is found by
  Newton safeguarded with bisection, to |z - h| <= Z_TOL = 1e-12 mm.

marching.py walks the grid's cells (it needs nothing else of a patch);
chords.py refines the chords between the crossings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bspline import BSplineSurface, basis_derivatives, basis_matrix, find_span, knot_breaks
from ..tessellate import adaptive_params
from ..topology import side_uv

Z_TOL = 1e-12           # |z - h| of a converged crossing, mm
# A peak, pit or saddle becomes a grid line when the grid would get it wrong
# by more than CRIT_DELTA x chord_tol in height: the caps (holes) the grid
# may miss are lower (shallower) than that -- the section of a surface
# within that distance of the true one.
CRIT_DELTA = 0.5


# ---------------------------------------------------------------- the grid

def slice_params(surf: BSplineSurface, direction: int, grid_tol: float,
                 min_per_span: int = 3, max_per_span: int = 24) -> np.ndarray:
    """Knot-aligned parameters: every span cut into n equal intervals,
    min_per_span <= n <= max_per_span, n from the chord tolerance grid_tol."""
    p = surf.degree[direction]
    knots = surf.knots_u if direction == 0 else surf.knots_v
    br = knot_breaks(knots, p)
    # a density heuristic only (chords are refined later): 2 probes per span
    ad = adaptive_params(surf, grid_tol, direction, probe=2, max_per_span=max_per_span)
    cnt = np.diff(np.searchsorted(ad, br))
    n = np.clip(cnt, min_per_span, max_per_span)
    h = np.diff(br)
    reps = np.repeat(np.arange(len(h)), n)
    frac = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    return np.append(br[reps] + h[reps] * frac / n[reps], br[-1])


def refine_side(surf: BSplineSurface, side: int, t: np.ndarray, tol: float,
                max_rounds: int = 40) -> np.ndarray:
    """Parameters along a side (rising, containing t) whose x, y chords are
    within tol of the boundary curve (checked at 1/4, 1/2 and 3/4)."""
    t = np.asarray(t, dtype=float)
    for _ in range(max_rounds):
        u, v = side_uv(surf, side, t)
        p = surf.evaluate(u, v)[:, :2]
        f = np.array([0.25, 0.5, 0.75])
        tm = (t[:-1, None] + np.diff(t)[:, None] * f).ravel()
        um, vm = side_uv(surf, side, tm)
        m = surf.evaluate(um, vm)[:, :2].reshape(-1, 3, 2)
        dev = _dist_to_segment(m, p[:-1, None, :], p[1:, None, :]).max(axis=1)
        bad = dev > tol
        if not bad.any():
            return t
        t = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])[bad]]))
    return t


def _dist_to_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    l2 = np.einsum("...i,...i->...", ab, ab)
    s = np.clip(np.einsum("...i,...i->...", x - a, ab) / np.where(l2 > 0, l2, 1.0), 0.0, 1.0)
    return np.linalg.norm(x - a - s[..., None] * ab, axis=-1)


def _merge_params(base: np.ndarray, extra: list[np.ndarray]) -> np.ndarray:
    if not extra:
        return base
    t = np.unique(np.concatenate([base] + extra))
    lo, hi = base[0], base[-1]
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = np.diff(t) > 1e-12 * (hi - lo)
    keep[-1] = True
    t = t[keep]
    t[0], t[-1] = lo, hi
    return t


@dataclass(eq=False)
class SliceGrid:
    """Everything about one patch that does not depend on the planes."""

    surf: BSplineSurface
    index: int                      # the patch's index in the spec
    outer: tuple[bool, bool, bool, bool]    # sides that carry a wall (slab)
    us: np.ndarray
    vs: np.ndarray
    xyz: np.ndarray                 # (nu, nv, 3)
    zc: np.ndarray                  # (nu-1, nv-1) z at the cell centres
    span_u: np.ndarray              # knot span of each u interval
    span_v: np.ndarray
    line_u: np.ndarray              # (ncu, nv, 2, 4): u-lines at v_j: values, d/dv
    line_v: np.ndarray              # (nu, ncv, 2, 4): v-lines at u_i: values, d/du
    power_u: np.ndarray = field(default=None)   # (nu-1, p+1, p+1): control values -> power coefficients
    power_v: np.ndarray = field(default=None)   # (nv-1, q+1, q+1)
    perimeter: np.ndarray = field(default=None)     # (P, 2) grid nodes, CCW, cyclic
    perim_side: np.ndarray = field(default=None)    # side of the step P[n] -> P[n+1]

    @property
    def zmin(self) -> float:
        return float(self.xyz[..., 2].min())

    @property
    def zmax(self) -> float:
        return float(self.xyz[..., 2].max())


def make_grid(surf: BSplineSurface, index: int, outer=(False,) * 4, *, grid_tol: float = 0.02,
              chord_tol: float = 0.001, min_per_span: int = 3,
              max_per_span: int = 24) -> SliceGrid:
    p, q = surf.degree
    us = slice_params(surf, 0, grid_tol, min_per_span, max_per_span)
    vs = slice_params(surf, 1, grid_tol, min_per_span, max_per_span)
    # the walls' section is the boundary curve: refine the outer sides to chord_tol
    eu = [refine_side(surf, s, us, chord_tol) for s in (0, 2) if outer[s]]
    ev = [refine_side(surf, s, vs, chord_tol) for s in (1, 3) if outer[s]]
    us, vs = _merge_params(us, eu), _merge_params(vs, ev)
    # critical points of z (peaks, pits, saddles; and extrema along the sides)
    # become grid lines, so that no small cap of a plane falls between nodes
    cu, cv = critical_params(surf, us, vs, delta=CRIT_DELTA * chord_tol)
    us, vs = _merge_params(us, [cu]), _merge_params(vs, [cv])
    return grid_on(surf, index, outer, us, vs)


def with_lines(grid: SliceGrid, us=(), vs=()) -> SliceGrid:
    """The grid with the intervals that hold the parameters us (vs) halved:
    a finer grid where it was too coarse (at most one new line per interval)."""
    def halve(t, x):
        x = np.asarray(x, dtype=float)
        if not len(x):
            return t
        i = np.unique(np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2))
        return _merge_params(t, [0.5 * (t[i] + t[i + 1])])
    return grid_on(grid.surf, grid.index, grid.outer, halve(grid.us, us), halve(grid.vs, vs))


def grid_on(surf: BSplineSurface, index: int, outer, us: np.ndarray, vs: np.ndarray) -> SliceGrid:
    """The plane-independent data of the grid us x vs."""
    p, q = surf.degree
    pw = surf.homogeneous
    bu = basis_matrix(surf.knots_u, p, us, 1)        # (2, Mu, ncu)
    bv = basis_matrix(surf.knots_v, q, vs, 1)        # (2, Mv, ncv)
    # (BLAS products in a fixed order: einsum's optimiser may pick a huge intermediate)
    line_u = np.tensordot(pw, bv, axes=([1], [2])).transpose(0, 3, 2, 1)   # (ncu, Mv, 2, 4)
    line_v = np.tensordot(bu, pw, axes=([2], [0])).transpose(1, 2, 0, 3)   # (Mu, ncv, 2, 4)
    line_u = np.ascontiguousarray(line_u)
    line_v = np.ascontiguousarray(line_v)
    hom = np.tensordot(bu[0], line_u[:, :, 0, :], axes=([1], [0]))        # (Mu, Mv, 4)
    xyz = hom[..., :3] / hom[..., 3:]
    uc, vc = 0.5 * (us[1:] + us[:-1]), 0.5 * (vs[1:] + vs[:-1])
    zc = surf.grid(uc, vc)[..., 2]
    span_u = find_span(surf.knots_u, p, us[:-1])
    span_v = find_span(surf.knots_v, q, vs[:-1])
    g = SliceGrid(surf, index, tuple(bool(o) for o in outer), us, vs, xyz, zc,
                  span_u, span_v, line_u, line_v,
                  _power_matrices(surf.knots_u, p, us, span_u),
                  _power_matrices(surf.knots_v, q, vs, span_v))
    g.perimeter, g.perim_side = _perimeter(len(us), len(vs))
    return g


def critical_params(surf: BSplineSurface, us: np.ndarray, vs: np.ndarray,
                    delta: float = 1e-5, max_iter: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Parameters (u's, v's) of the critical points of z(u, v) that the grid
    would misrepresent by more than delta (mm).

    Inside: cells where both z_u and z_v change sign among the corners (and
    z is not flat) seed Newton on grad z = 0; a converged point with a
    non-singular Hessian counts if it is a peak (pit) higher (lower) than
    every corner of its cell by more than delta -- else the caps the grid
    misses are less than delta high -- or a saddle whose height differs
    from the cell centre's (which resolves the cell's saddle case) by more
    than delta.  Along the four sides: z' changing sign between neighbouring
    nodes is bracketed and bisected; the extremum counts if it passes both
    nodes by more than delta.  Flat regions (plateaus, groove floors) have
    no isolated critical points and need none: their grid nodes carry them."""
    d = surf.grid_derivatives(us, vs, 1)
    z, zu, zv = d[..., 0, 0, 2], d[..., 1, 0, 2], d[..., 0, 1, 2]
    (u0, u1), (v0, v1) = surf.domain
    lo, hi = np.array([u0, v0]), np.array([u1, v1])
    out_u, out_v = [], []

    def changes(a):
        c = np.stack([a[:-1, :-1], a[1:, :-1], a[1:, 1:], a[:-1, 1:]])
        return (c.min(axis=0) < 0) & (c.max(axis=0) > 0)

    zc = np.stack([z[:-1, :-1], z[1:, :-1], z[1:, 1:], z[:-1, 1:]])
    live = np.ptp(zc, axis=0) > 1e-9
    ci, cj = np.nonzero(changes(zu) & changes(zv) & live)
    if len(ci):
        uv = np.column_stack([0.5 * (us[ci] + us[ci + 1]), 0.5 * (vs[cj] + vs[cj + 1])])
        cell = np.column_stack([us[ci + 1] - us[ci], vs[cj + 1] - vs[cj]])
        ok = np.zeros(len(uv), dtype=bool)
        for _ in range(max_iter):
            dd = surf.derivatives(uv[:, 0], uv[:, 1], order=2)
            g = np.column_stack([dd[:, 1, 0, 2], dd[:, 0, 1, 2]])
            a, b, c = dd[:, 2, 0, 2], dd[:, 1, 1, 2], dd[:, 0, 2, 2]
            det = a * c - b * b
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.column_stack([(c * g[:, 0] - b * g[:, 1]) / det,
                                        (a * g[:, 1] - b * g[:, 0]) / det])
            step = np.clip(np.nan_to_num(step), -cell, cell)
            uv = np.clip(uv - step, lo, hi)
            ok = np.all(np.abs(step) <= 1e-13 * (hi - lo), axis=1)
            if ok.all():
                break
        dd = surf.derivatives(uv[:, 0], uv[:, 1], order=2)
        g = np.hypot(dd[:, 1, 0, 2], dd[:, 0, 1, 2])
        a, b, c = dd[:, 2, 0, 2], dd[:, 1, 1, 2], dd[:, 0, 2, 2]
        scale = np.abs(a) + np.abs(b) + np.abs(c)
        good = ok & (np.abs(a * c - b * b) > 1e-8 * scale * scale) & (g <= 1e-9 * (scale + 1e-300) * np.max(hi - lo))
        good &= np.all((uv > lo) & (uv < hi), axis=1)
        uv, a, b, c, zs_ = uv[good], a[good], b[good], c[good], dd[good, 0, 0, 2]
        i = np.clip(np.searchsorted(us, uv[:, 0], side="right") - 1, 0, len(us) - 2)
        j = np.clip(np.searchsorted(vs, uv[:, 1], side="right") - 1, 0, len(vs) - 2)
        corners = np.stack([z[i, j], z[i + 1, j], z[i + 1, j + 1], z[i, j + 1]])
        det = a * c - b * b
        peak = (det > 0) & (a < 0) & (zs_ - corners.max(axis=0) > delta)
        pit = (det > 0) & (a > 0) & (corners.min(axis=0) - zs_ > delta)
        centre = surf.evaluate(0.5 * (us[i] + us[i + 1]), 0.5 * (vs[j] + vs[j + 1]))[:, 2]
        saddle = (det < 0) & (np.abs(centre - zs_) > delta)
        keep = peak | pit | saddle
        out_u.append(uv[keep, 0])
        out_v.append(uv[keep, 1])
    # extrema of z along the sides
    for side, t, dz in ((0, us, zu[:, 0]), (2, us, zu[:, -1]), (1, vs, zv[-1, :]), (3, vs, zv[0, :])):
        k = np.flatnonzero((dz[:-1] < 0) & (dz[1:] > 0) | (dz[:-1] > 0) & (dz[1:] < 0))
        if not len(k):
            continue
        a, b = t[k].copy(), t[k + 1].copy()
        sa = np.sign(dz[k])
        for _ in range(60):
            m = 0.5 * (a + b)
            uu, vv = side_uv(surf, side, m)
            dd = surf.derivatives(uu, vv, order=1)
            dm = dd[:, 1, 0, 2] if side in (0, 2) else dd[:, 0, 1, 2]
            same = np.sign(dm) == sa
            a, b = np.where(same, m, a), np.where(same, b, m)
            if np.all(b - a <= 1e-14 * (t[-1] - t[0])):
                break
        m = 0.5 * (a + b)
        uu, vv = side_uv(surf, side, m)
        zm = surf.evaluate(uu, vv)[:, 2]
        zn = z[:, 0] if side == 0 else z[:, -1] if side == 2 else z[-1, :] if side == 1 else z[0, :]
        za, zb = zn[k], zn[k + 1]
        far = (zm - np.maximum(za, zb) > delta) | (np.minimum(za, zb) - zm > delta)
        (out_u if side in (0, 2) else out_v).append(m[far])
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    return cat(out_u), cat(out_v)


def _perimeter(nu: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    i0 = np.arange(nu - 1)
    j1 = np.arange(nv - 1)
    i2 = np.arange(nu - 1, 0, -1)
    j3 = np.arange(nv - 1, 0, -1)
    pts = np.concatenate([
        np.column_stack([i0, np.zeros_like(i0)]),
        np.column_stack([np.full_like(j1, nu - 1), j1]),
        np.column_stack([i2, np.full_like(i2, nv - 1)]),
        np.column_stack([np.zeros_like(j3), j3]),
    ])
    side = np.concatenate([np.full(nu - 1, 0), np.full(nv - 1, 1), np.full(nu - 1, 2), np.full(nv - 1, 3)])
    return pts, side


# ---------------------------------------------------------------- roots on grid lines

def _power_matrices(knots, p, t, span) -> np.ndarray:
    """Per grid interval [t_i, t_i+1]: the matrix taking the p+1 control
    values of its knot span to the power coefficients in tau = (t - t_i) /
    (t_i+1 - t_i), tau in [0, 1] (a well-conditioned local basis)."""
    n = len(t) - 1
    tau = np.linspace(0.0, 1.0, p + 1)
    x = (t[:-1, None] + np.diff(t)[:, None] * tau).ravel()
    b = basis_derivatives(knots, p, x, np.repeat(span, p + 1), 0)[:, 0, :].reshape(n, p + 1, p + 1)
    vander = tau[:, None] ** np.arange(p + 1)[None, :]
    return np.linalg.solve(vander[None], b)                     # (n, p+1 coefficient, p+1 control)


def _horner(c: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value and derivative of sum c[..., k] x^k (coefficients on the last axis
    of c, or c (N, p+1, m) with x (N,): then on axis 1)."""
    if c.ndim == 3:
        x = x[:, None]
        val = c[:, -1]
        der = np.zeros_like(val)
        for k in range(c.shape[1] - 2, -1, -1):
            der = der * x + val
            val = val * x + c[:, k]
        return val, der
    val = c[:, -1].copy()
    der = np.zeros_like(val)
    for k in range(c.shape[1] - 2, -1, -1):
        der = der * x + val
        val = val * x + c[:, k]
    return val, der


def power_roots(m, coef, inv, a, b, za, h):
    """Roots of z = h on grid edges [a, b] (one sign change), in the local
    power basis: Newton safeguarded by bisection on tau in [0, 1].

    Per edge (an edge crosses many planes on a steep wall): m (E, p+1, p+1)
    power matrices, coef (E, p+1, 2, 4) homogeneous control values of the
    line and of its cross derivative; inv maps each crossing to its edge.
    Returns t, r, r_t, r_x per crossing."""
    pw = np.matmul(m, coef[:, :, 0, :])[inv]                  # (N, p+1, 4): line, power basis
    px = np.matmul(m, coef[:, :, 1, :])[inv]                  # cross derivative
    g = pw[:, :, 2] - h[:, None] * pw[:, :, 3]                # w (z - h)
    w = pw[:, :, 3]
    hi_pos = ~(za > h)              # g(1) > 0 when g(0) <= 0
    tl = np.zeros(len(h))           # g <= 0 side ... oriented below
    th = np.ones(len(h))
    flip = ~hi_pos
    tl[flip], th[flip] = 1.0, 0.0   # tl: g <= 0, th: g > 0
    g0, g1 = g[:, 0], g.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.clip(g0 / (g0 - g1), 0.0, 1.0)
    x = np.where(np.isfinite(x), x, 0.5)
    # plain Newton first, on all crossings at once (a short polynomial piece
    # from the chord's root: quadratic convergence in a few steps) ...
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(3):
            gv, gd = _horner(g, x)
            nx = x - gv / gd
            x = np.where(np.isfinite(nx), np.clip(nx, 0.0, 1.0), x)
    gv = _horner(g, x)[0]
    wv = _horner(w, x)[0]
    # ... then the safeguarded iteration for the few that did not converge
    act = np.flatnonzero(~(np.abs(gv) <= Z_TOL * np.abs(wv)))
    for _ in range(100):
        if not len(act):
            break
        gv, gd = _horner(g[act], x[act])
        wv = _horner(w[act], x[act])[0]
        pos = gv > 0
        th[act] = np.where(pos, x[act], th[act])
        tl[act] = np.where(pos, tl[act], x[act])
        lo = np.minimum(tl[act], th[act])
        hi = np.maximum(tl[act], th[act])
        with np.errstate(divide="ignore", invalid="ignore"):
            nx = x[act] - gv / gd
        ok = np.isfinite(nx) & (nx > lo) & (nx < hi)
        nx = np.where(ok, nx, 0.5 * (lo + hi))
        done = (np.abs(gv) <= Z_TOL * np.abs(wv)) | (hi - lo <= 1e-15)
        x[act] = np.where(done, x[act], nx)
        act = act[~done]
    P, Pd = _horner(pw, x)
    Px = _horner(px, x)[0]
    wgt = P[:, 3:]
    r = P[:, :3] / wgt
    span = (b - a)[:, None]
    rt = (Pd[:, :3] - r * Pd[:, 3:]) / wgt / span
    rx = (Px[:, :3] - r * Px[:, 3:]) / wgt
    return a + (b - a) * x, r, rt, rx
