"""Refining the chords of a section: points on the contour z(u, v) = h
between two known ones, and the tests that say when a chord is good enough.

* `chord_ok`: a chord is within tol of its arc, judged by the end tangents;
* `arc_midpoints`: a point of the contour arc between two chord ends, kept
  in the marching cell the chord crosses (Newton along the gradient from
  the chord's middle, else a root on the chord's perpendicular bisector);
* `project_to_contour`: points of the contour near given parameters, along
  the gradient (also the tests' check that a vertex lies on its contour);
* `chord_height_error`: how far a chord is from the surface, vertically
  (the criterion for a chord joining two branches closer than the grid).

All vectorised over the chords; section.py drives the halving.
"""

from __future__ import annotations

import numpy as np

from ..bspline import BSplineSurface
from .slice_grid import Z_TOL

BOX_PAD = 0.25          # arc_midpoints searches the chord's cell widened by this fraction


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


def chord_ok(a_xy, b_xy, a_tan, b_tan, tol):
    """Chords a-b within tol of their arc, judged by the end tangents.

    An arc leaving its chord at angle theta deviates from it by about
    L theta / 4 (exact for a circle; a cubic arc with end angles up to theta
    stays within 4/27 L theta); a chord whose ends turn by more than 60
    degrees, or where the tangent is unknown, is not accepted."""
    c = b_xy - a_xy
    L = np.linalg.norm(c, axis=1)
    cu = c / np.where(L > 0, L, 1.0)[:, None]
    la = np.linalg.norm(a_tan, axis=1)
    lb = np.linalg.norm(b_tan, axis=1)
    ua = a_tan / np.where(la > 0, la, 1.0)[:, None]
    ub = b_tan / np.where(lb > 0, lb, 1.0)[:, None]
    cos_a = np.einsum("ij,ij->i", ua, cu)
    cos_b = np.einsum("ij,ij->i", ub, cu)
    sin_a = np.abs(ua[:, 0] * cu[:, 1] - ua[:, 1] * cu[:, 0])
    sin_b = np.abs(ub[:, 0] * cu[:, 1] - ub[:, 1] * cu[:, 0])
    ang = np.maximum(np.arcsin(np.minimum(sin_a, 1.0)), np.arcsin(np.minimum(sin_b, 1.0)))
    good = (la > 0) & (lb > 0) & (cos_a > 0.5) & (cos_b > 0.5) & (L * ang / 4.0 <= tol)
    return good | (L <= 1e-3 * tol)
