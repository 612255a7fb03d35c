"""Contours z(u, v) = h of B-spline patches, for many planes at once.

Per patch, plane-independent work is done once (`make_grid` -> SliceGrid):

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
  NURBS): crossing points are exact 1-D roots and come with r_u and r_v.

Per batch of planes (`patch_contours`), all vectorised over (edge, plane)
and (cell, plane) pairs:

* crossings: a grid edge crosses plane h where exactly one end has z > h;
  the root of w(t) (z(t) - h) (a polynomial, also for NURBS) is found by
  Newton safeguarded with bisection, to |z - h| <= 1e-12 mm;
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

The result is a directed graph (each node one successor) of crossing nodes
and wall nodes; section.py links the pieces of all patches (loops.py),
orders them and refines their chords with `chord_ok` / `arc_midpoints`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bspline import BSplineSurface, basis_derivatives, basis_matrix, find_span
from ..solid import side_uv
from ..tessellate import adaptive_params

CONTOUR, WALL = 0, 1
Z_TOL = 1e-12           # |z - h| of a converged crossing, mm
# A peak, pit or saddle becomes a grid line when the grid would get it wrong
# by more than CRIT_DELTA x chord_tol in height: the caps (holes) the grid
# may miss are lower (shallower) than that -- the section of a surface
# within that distance of the true one.
CRIT_DELTA = 0.5
BOX_PAD = 0.25          # arc_midpoints searches the chord's cell widened by this fraction


# ---------------------------------------------------------------- the grid

def _breaks(knots: np.ndarray, p: int) -> np.ndarray:
    return np.unique(knots[p:len(knots) - p])


def slice_params(surf: BSplineSurface, direction: int, grid_tol: float,
                 min_per_span: int = 3, max_per_span: int = 24) -> np.ndarray:
    """Knot-aligned parameters: every span cut into n equal intervals,
    min_per_span <= n <= max_per_span, n from the chord tolerance grid_tol."""
    p = surf.degree[direction]
    knots = surf.knots_u if direction == 0 else surf.knots_v
    br = _breaks(knots, p)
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


def with_lines(g: SliceGrid, us=(), vs=()) -> SliceGrid:
    """The grid with the intervals that hold the parameters us (vs) halved:
    a finer grid where it was too coarse (at most one new line per interval)."""
    def halve(t, x):
        x = np.asarray(x, dtype=float)
        if not len(x):
            return t
        i = np.unique(np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2))
        return _merge_params(t, [0.5 * (t[i] + t[i + 1])])
    return grid_on(g.surf, g.index, g.outer, halve(g.us, us), halve(g.vs, vs))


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


def _unique_sorted(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unique values, inverse) of a sorted array."""
    if not len(e):
        return e, np.zeros(0, dtype=np.int64)
    start = np.concatenate([[True], e[1:] != e[:-1]])
    return e[start], np.cumsum(start) - 1


def _power_roots(m, coef, inv, a, b, za, h):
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


def patch_contours(g: SliceGrid, zs: np.ndarray) -> PatchGraph:
    """Crossings, marching-squares segments and wall segments for the sorted,
    already perturbed plane heights zs."""
    surf = g.surf
    p, q = surf.degree
    Z = g.xyz[..., 2]
    nu, nv = Z.shape
    n_ue = (nu - 1) * nv

    # -- u-edges: (i, j) -> (i+1, j), id i*nv + j; v-edges (i, j) -> (i, j+1)
    za_u, zb_u = Z[:-1, :].ravel(), Z[1:, :].ravel()
    za_v, zb_v = Z[:, :-1].ravel(), Z[:, 1:].ravel()
    k0u, k1u = _ranges(np.minimum(za_u, zb_u), np.maximum(za_u, zb_u), zs)
    k0v, k1v = _ranges(np.minimum(za_v, zb_v), np.maximum(za_v, zb_v), zs)
    k0 = np.concatenate([k0u, k0v])
    k1 = np.concatenate([k1u, k1v])
    cnt = np.maximum(k1 - k0, 0)
    off = np.cumsum(cnt) - cnt
    eid, plane = _expand(k0, k1)
    h = zs[plane]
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
        spu = g.span_u[iu_]
        coef = g.line_u[spu[:, None] - p + np.arange(p + 1), ju_[:, None]]   # (E, p+1, 2, 4)
        t, r, rt, rx = _power_roots(g.power_u[iu_], coef, inv, g.us[i], g.us[i + 1], Z[i, j], h[isu])
        uv[isu] = np.column_stack([t, g.vs[j]])
        xyz[isu] = r
        tan[isu] = _tangent(rt, rx)
    isv = ~isu
    if isv.any():
        e = eid[isv] - n_ue
        i, j = np.divmod(e, nv - 1)
        ue, inv = _unique_sorted(e)
        iv_, jv_ = np.divmod(ue, nv - 1)
        spv = g.span_v[jv_]
        coef = g.line_v[iv_[:, None], spv[:, None] - q + np.arange(q + 1)]
        t, r, rt, rx = _power_roots(g.power_v[jv_], coef, inv, g.vs[j], g.vs[j + 1], Z[i, j], h[isv])
        uv[isv] = np.column_stack([g.us[i], t])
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
    ck0, ck1 = _ranges(lo, hi, zs)
    cell, cplane = _expand(ck0, ck1)
    if len(cell):
        ci, cj = np.divmod(cell, nv - 1)
        hh = zs[cplane]
        case = ((Z[ci, cj] > hh).astype(np.int64) | ((Z[ci + 1, cj] > hh) << 1)
                | ((Z[ci + 1, cj + 1] > hh) << 2) | ((Z[ci, cj + 1] > hh) << 3))
        centre = (g.zc[ci, cj] > hh).astype(np.int64)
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
            box[a] = np.column_stack([g.us[i_], g.us[i_ + 1], g.vs[j_], g.vs[j_ + 1]])
            starts.append(np.full(len(cell), -1, dtype=np.int64))
            starts[-1][r_] = a
        # saddle cells: the start nodes of their two pieces
        saddles = np.column_stack(starts) if len(starts) == 2 else np.zeros((0, 2), np.int64)
        saddles = saddles[(saddles >= 0).all(axis=1)] if len(saddles) else saddles
    else:
        saddles = np.zeros((0, 2), dtype=np.int64)

    # -- walls along outer sides
    nodes_extra = _walls(g, zs, succ, chord, cross_id, n_ue, nv)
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
    return PatchGraph(g, plane, uv, xyz, tan, kind, succ, chord, box, saddles)


def _walls(g: SliceGrid, zs, succ, chord, cross_id, n_ue, nv):
    """Wall nodes and segments of the outer sides (modifies succ / chord of
    the crossings that start or end a wall run)."""
    outer = np.array(g.outer)
    if not outer.any():
        return None
    P, side = g.perimeter, g.perim_side
    n_p = len(P)
    step_outer = outer[side]                            # step n: P[n] -> P[n+1]
    node_outer = step_outer | np.roll(step_outer, 1)    # node n touches an outer step
    Z = g.xyz[..., 2]
    zn = Z[P[:, 0], P[:, 1]]
    cnt = np.where(node_outer, np.searchsorted(zs, zn, side="left"), 0)   # planes below z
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
    w_xyz = g.xyz[nn[:, 0], nn[:, 1]].copy()
    w_xyz[:, 2] = zs[wplane]
    w_uv = np.column_stack([g.us[nn[:, 0]], g.vs[nn[:, 1]]])
    return wplane, w_uv, w_xyz, w_succ, w_chord


# ---------------------------------------------------------------- refinement

def _line_root(surf: BSplineSurface, uv0, dirn, h, ta, tb, lo, hi, max_iter: int = 60):
    """Root of f(t) = z(uv0 + t dirn) - h between ta and tb, where f changes
    sign: Newton safeguarded by bisection.  Points are kept in [lo, hi]
    (per point).  Returns the parameters uv."""
    fa = surf.evaluate(*(np.clip(uv0 + ta[:, None] * dirn, lo, hi).T))[:, 2] - h
    tpos = np.where(fa > 0, ta, tb)         # f > 0 there
    tneg = np.where(fa > 0, tb, ta)
    t = 0.5 * (ta + tb)
    act = np.arange(len(t))
    for _ in range(max_iter):
        if not len(act):
            break
        uv = np.clip(uv0[act] + t[act, None] * dirn[act], lo[act], hi[act])
        d = surf.derivatives(uv[:, 0], uv[:, 1], order=1)
        f = d[:, 0, 0, 2] - h[act]
        df = d[:, 1, 0, 2] * dirn[act, 0] + d[:, 0, 1, 2] * dirn[act, 1]
        pos = f > 0
        tpos[act] = np.where(pos, t[act], tpos[act])
        tneg[act] = np.where(pos, tneg[act], t[act])
        a, b = np.minimum(tpos[act], tneg[act]), np.maximum(tpos[act], tneg[act])
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = t[act] - f / df
        good = np.isfinite(tn) & (tn > a) & (tn < b)
        tn = np.where(good, tn, 0.5 * (a + b))
        done = (np.abs(f) <= Z_TOL) | (b - a <= 1e-15 * (np.abs(a) + np.abs(b)) + 1e-300)
        t[act] = np.where(done, t[act], tn)
        act = act[~done]
    return np.clip(uv0 + t[:, None] * dirn, lo, hi)


def _domain_box(surf: BSplineSurface, n: int):
    (u0, u1), (v0, v1) = surf.domain
    return np.tile([u0, v0], (n, 1)), np.tile([u1, v1], (n, 1))


def project_to_contour(surf: BSplineSurface, uv0: np.ndarray, h: np.ndarray,
                       reach: np.ndarray, lo=None, hi=None, max_iter: int = 30):
    """Points of z(u, v) = h near uv0, along the gradient direction at uv0.

    Newton on the line uv0 + t d (d the unit gradient of z in (u, v) at uv0),
    |t| <= reach, bisection once the root is bracketed; kept in the box
    [lo, hi] (per point; the domain by default).  Returns (uv, r, r_u, r_v, ok)."""
    n = len(uv0)
    if lo is None:
        lo, hi = _domain_box(surf, n)
    d = surf.derivatives(uv0[:, 0], uv0[:, 1], order=1)
    grad = np.column_stack([d[:, 1, 0, 2], d[:, 0, 1, 2]])
    gl = np.linalg.norm(grad, axis=1)
    dirn = grad / np.where(gl > 0, gl, 1.0)[:, None]
    t = np.zeros(n)
    tl = np.full(n, -np.inf)   # f <= 0 side
    th = np.full(n, np.inf)    # f > 0 side
    uv = uv0.copy()
    f = d[:, 0, 0, 2] - h
    df = np.einsum("ij,ij->i", grad, dirn)
    R, RU, RV = d[:, 0, 0].copy(), d[:, 1, 0].copy(), d[:, 0, 1].copy()
    ok = np.zeros(n, dtype=bool)
    act = np.arange(n)
    for _ in range(max_iter):
        fa = f[act]
        pos = fa > 0
        th[act] = np.where(pos, np.minimum(th[act], t[act]), th[act])
        tl[act] = np.where(pos, tl[act], np.maximum(tl[act], t[act]))
        done = np.abs(fa) <= Z_TOL
        ok[act[done]] = True
        act = act[~done]
        if not len(act):
            break
        fa, dfa = f[act], df[act]
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = t[act] - fa / dfa
        bracket = np.isfinite(tl[act]) & np.isfinite(th[act])
        lo_b = np.where(bracket, np.minimum(tl[act], th[act]), -reach[act])
        hi_b = np.where(bracket, np.maximum(tl[act], th[act]), reach[act])
        good = np.isfinite(tn) & (tn > lo_b) & (tn < hi_b)
        tn = np.where(good, tn, np.where(bracket, 0.5 * (lo_b + hi_b),
                                         np.clip(np.nan_to_num(tn), lo_b, hi_b)))
        t[act] = tn
        uv[act] = np.clip(uv0[act] + tn[:, None] * dirn[act], lo[act], hi[act])
        dd = surf.derivatives(uv[act, 0], uv[act, 1], order=1)
        f[act] = dd[:, 0, 0, 2] - h[act]
        df[act] = np.einsum("ij,ij->i", np.column_stack([dd[:, 1, 0, 2], dd[:, 0, 1, 2]]), dirn[act])
        R[act], RU[act], RV[act] = dd[:, 0, 0], dd[:, 1, 0], dd[:, 0, 1]
    ok &= np.abs(R[:, 2] - h) <= 1e3 * Z_TOL
    return uv, R, RU, RV, ok


_BISECTOR_STEPS = np.array([0.125, -0.125, 0.25, -0.25, 0.5, -0.5, 1.0, -1.0, 2.0, -2.0])


def arc_midpoints(surf: BSplineSurface, a_uv, b_uv, a_xy, b_xy, h, box=None):
    """A point of the contour arc between chord ends a and b, near its middle.

    The search stays in the marching cell the chord crosses (box: u0, u1,
    v0, v1 per chord): the pieces of different cells then never overlap,
    even where a cell joined two branches of a contour that pass closer than
    the grid resolves.  First Newton along the gradient from the chord's
    middle in (u, v).  The point is accepted only if it lies beside the chord
    (its foot on the chord strictly between the ends), its tangent runs the
    chord's way and it is within two chord lengths: otherwise it may be on
    another branch (a pit's next wall, the far side of a sharp corner).  Then
    the arc is looked for on the chord's perpendicular bisector in (u, v) --
    the arc from a to b must cross it -- at the sign change of z - h nearest
    to the chord, up to two chord lengths away.  Returns (uv, r, r_u, r_v, ok)."""
    n = len(a_uv)
    if box is None:
        lo, hi = _domain_box(surf, n)
    else:
        # the cell, widened by a quarter on every side: an arc may bulge out of
        # its cell a little where a cell edge is crossed twice between nodes
        lo, hi = box[:, [0, 2]], box[:, [1, 3]]
        pad = BOX_PAD * (hi - lo)
        (u0, u1), (v0, v1) = surf.domain
        lo = np.maximum(lo - pad, [u0, v0])
        hi = np.minimum(hi + pad, [u1, v1])
    mid = 0.5 * (a_uv + b_uv)
    luv = np.linalg.norm(b_uv - a_uv, axis=1)
    uv, r, ru, rv, ok = project_to_contour(surf, mid, h, 2.0 * luv, lo, hi)
    ok &= _beside(r[:, :2], ru, rv, a_xy, b_xy)
    bad = np.flatnonzero(~ok)
    if len(bad):
        c = b_uv[bad] - a_uv[bad]
        perp = np.column_stack([-c[:, 1], c[:, 0]])           # length luv
        m = mid[bad]
        hb = h[bad]
        lb, ub = lo[bad], hi[bad]
        f0 = surf.evaluate(m[:, 0], m[:, 1])[:, 2] - hb
        ts = _BISECTOR_STEPS[None, :] * np.ones((len(bad), 1))
        pts = np.clip(m[:, None, :] + ts[..., None] * perp[:, None, :], lb[:, None, :], ub[:, None, :])
        fz = surf.evaluate(pts[..., 0].ravel(), pts[..., 1].ravel())[:, 2].reshape(ts.shape) - hb[:, None]
        flip = (fz > 0) != (f0 > 0)[:, None]
        has = flip.any(axis=1)
        k = np.argmax(flip, axis=1)
        # bracket: from the half step on the same side (tested, no flip) to the flip
        t1 = _BISECTOR_STEPS[k]
        t0 = np.where(np.abs(t1) > 0.125, t1 / 2.0, 0.0)
        sel = np.flatnonzero(has)
        if len(sel):
            uvb = _line_root(surf, m[sel], perp[sel], hb[sel], t0[sel], t1[sel], lb[sel], ub[sel])
            d = surf.derivatives(uvb[:, 0], uvb[:, 1], order=1)
            okb = np.abs(d[:, 0, 0, 2] - hb[sel]) <= 1e3 * Z_TOL
            okb &= _beside(d[:, 0, 0, :2], d[:, 1, 0], d[:, 0, 1], a_xy[bad[sel]], b_xy[bad[sel]],
                           loose=True)
            idx = bad[sel]
            uv[idx], r[idx], ru[idx], rv[idx] = uvb, d[:, 0, 0], d[:, 1, 0], d[:, 0, 1]
            ok[idx] = okb
    return uv, r, ru, rv, ok


def chord_height_error(surf: BSplineSurface, a_uv, b_uv, h) -> np.ndarray:
    """max |z - h| at 1/4, 1/2, 3/4 of the chords in (u, v): how far the
    chord is from lying on the surface, measured vertically."""
    f = np.array([0.25, 0.5, 0.75])
    p = a_uv[:, None, :] + f[None, :, None] * (b_uv - a_uv)[:, None, :]
    z = surf.evaluate(p[..., 0].ravel(), p[..., 1].ravel())[:, 2].reshape(p.shape[:2])
    return np.abs(z - h[:, None]).max(axis=1)


def _beside(m, ru, rv, a, b, loose: bool = False):
    """m's foot on the chord a-b lies between the ends, m within two chord
    lengths, and (unless loose) the contour at m runs from a towards b."""
    c = b - a
    L2 = np.einsum("ij,ij->i", c, c)
    s = np.einsum("ij,ij->i", m - a, c) / np.where(L2 > 0, L2, 1.0)
    near = np.einsum("ij,ij->i", m - 0.5 * (a + b), m - 0.5 * (a + b)) <= 4.0 * L2
    good = (s > 0.0) & (s < 1.0) & near
    if not loose:
        n = np.cross(ru, rv)
        t = np.column_stack([-n[:, 1], n[:, 0]])
        good &= np.einsum("ij,ij->i", t, c) > 0
    return good


def chord_ok(pa, pb, ta, tb, tol):
    """Chords within tol of their arc, judged by the end tangents.

    An arc leaving its chord at angle theta deviates from it by about
    L theta / 4 (exact for a circle; a cubic arc with end angles up to theta
    stays within 4/27 L theta); a chord whose ends turn by more than 60
    degrees, or where the tangent is unknown, is not accepted."""
    c = pb - pa
    L = np.linalg.norm(c, axis=1)
    cu = c / np.where(L > 0, L, 1.0)[:, None]
    la = np.linalg.norm(ta, axis=1)
    lb = np.linalg.norm(tb, axis=1)
    ua = ta / np.where(la > 0, la, 1.0)[:, None]
    ub = tb / np.where(lb > 0, lb, 1.0)[:, None]
    cos_a = np.einsum("ij,ij->i", ua, cu)
    cos_b = np.einsum("ij,ij->i", ub, cu)
    sin_a = np.abs(ua[:, 0] * cu[:, 1] - ua[:, 1] * cu[:, 0])
    sin_b = np.abs(ub[:, 0] * cu[:, 1] - ub[:, 1] * cu[:, 0])
    ang = np.maximum(np.arcsin(np.minimum(sin_a, 1.0)), np.arcsin(np.minimum(sin_b, 1.0)))
    good = (la > 0) & (lb > 0) & (cos_a > 0.5) & (cos_b > 0.5) & (L * ang / 4.0 <= tol)
    return good | (L <= 1e-3 * tol)
