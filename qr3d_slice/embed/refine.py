"""Step 4: split into five patches and refine the middle one (§4.3).

The surface is split along the transient zone's border (u_A, u_F, then
v_G, v_L on the middle strip) into five patches, so the code's hundreds of
knots do not run across the whole surface.  The middle patch is refined
exactly with the transient and code knots, and then its control points are
replaced:

* code and buffer zone: control point (i, j) is put at the projection along
  -k of its planar position -- the code grid's line coordinate at its
  Greville abscissa -- so the net is the code's own square grid draped on
  the surface (the paper's Delta_i), and offsetting it along -k cuts the
  modules exactly where the planar code has them;
* transient zone: the planar position blends smoothly from the code grid's
  (extended) to the refined net's own, and the point is projected onto the
  original surface (the paper's orthogonal projection), so the net turns
  from the code's grid to the surface's iso-lines without a crease;
* the p rows along each border stay as the exact refinement made them, so
  the middle patch meets its neighbours exactly and with the original's
  continuity (C^(p-1) where the original is).

Original interior knots of the middle patch are kept (dropping any would
break the exact border); their extra control points take planar positions
by the same Greville rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bspline import BSplineSurface, greville
from ..projection import project_along
from .frame import QRFrame
from .knots import CodeKnots, extrapolate


@dataclass(frozen=True)
class RefinedSurface:
    left: BSplineSurface
    right: BSplineSurface
    bottom: BSplineSurface
    top: BSplineSurface
    middle: BSplineSurface       # refined, control points replaced, not grooved
    code_mask: np.ndarray        # (nu, nv) control points of the code + buffer zone
    planar: np.ndarray           # (nu, nv, 2) their planar (x, y) in the frame
    greville_u: np.ndarray
    greville_v: np.ndarray

    def patches(self, middle: BSplineSurface | None = None) -> list[BSplineSurface]:
        return [self.left, self.bottom, middle or self.middle, self.top, self.right]


def _weight(t: np.ndarray, lo_edge: float, code_lo: float, code_hi: float, hi_edge: float):
    """1 over the code, 0 at the border rows, smoothstep across the transient zone."""
    s = np.ones_like(t)
    a = t < code_lo
    s[a] = (t[a] - lo_edge) / (code_lo - lo_edge)
    b = t > code_hi
    s[b] = (hi_edge - t[b]) / (hi_edge - code_hi)
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3 - 2 * s)


def _insertable(knots: np.ndarray, degree: int, new: np.ndarray) -> np.ndarray:
    """The knots to insert: each one within rounding of a knot the patch has is that
    knot, and none raises a knot past the degree.  A code line can fall on a knot of
    full multiplicity (Open CASCADE's B-spline of a whole cylinder has one every
    120 degrees): the net has that line already, and one more would tear it."""
    eps = 1e-12 * max(1.0, float(np.abs(knots).max()))
    vals, mults = np.unique(knots, return_counts=True)
    count = dict(zip(vals.tolist(), mults.tolist()))
    out = []
    for t in np.sort(new):
        i = int(np.argmin(np.abs(vals - t)))
        t = float(vals[i]) if abs(vals[i] - t) <= eps else float(t)
        if count.get(t, 0) < degree:
            count[t] = count.get(t, 0) + 1
            out.append(t)
    return np.array(out)


def refine(surf: BSplineSurface, frame: QRFrame, ck: CodeKnots) -> RefinedSurface:
    p, q = surf.degree
    strips = surf.split(u=ck.u_span)
    left, strip, right = strips[0][0], strips[1][0], strips[2][0]
    cols = strip.split(v=ck.v_span)[0]
    bottom, middle, top = cols
    ref = middle.insert_knots(_insertable(middle.knots_u, p, np.concatenate([ck.u_transient, ck.u])),
                              _insertable(middle.knots_v, q, np.concatenate([ck.v_transient, ck.v])))
    gu, gv = greville(ref.knots_u, p), greville(ref.knots_v, q)
    nu, nv = ref.shape
    tol_u = 1e-9 * (ck.u[-1] - ck.u[0])
    tol_v = 1e-9 * (ck.v[-1] - ck.v[0])
    code_u = (gu >= ck.u[0] - tol_u) & (gu <= ck.u[-1] + tol_u)
    code_v = (gv >= ck.v[0] - tol_v) & (gv <= ck.v[-1] + tol_v)
    border_u = (np.arange(nu) < p) | (np.arange(nu) >= nu - p)
    border_v = (np.arange(nv) < q) | (np.arange(nv) >= nv - q)

    # Planar positions: the code grid's map at the Greville abscissae ...
    along_u = extrapolate(gu, ck.u, ck.u_lines)
    along_v = extrapolate(gv, ck.v, ck.v_lines)
    target = np.empty((nu, nv, 2))
    a, b = (0, 1) if ck.axis_u == 0 else (1, 0)
    target[..., a] = along_u[:, None]
    target[..., b] = along_v[None, :]
    # ... blended towards the refined net's own across the transient zone.
    own = frame.to_local(ref.control_points)[..., :2]
    su = _weight(gu, gu[p - 1], ck.u[0], ck.u[-1], gu[nu - p])
    sv = _weight(gv, gv[q - 1], ck.v[0], ck.v[-1], gv[nv - q])
    s = (su[:, None] * sv[None, :])[..., None]
    planar = s * target + (1 - s) * own
    moved = ~(border_u[:, None] | border_v[None, :])
    world = frame.to_world(planar[..., 0][moved], planar[..., 1][moved])
    start = np.column_stack([np.broadcast_to(gu[:, None], (nu, nv))[moved],
                             np.broadcast_to(gv[None, :], (nu, nv))[moved]])
    hit = project_along(surf, world, frame.k, start)
    pts = ref.control_points.copy()
    pts[moved] = hit.point
    code_mask = code_u[:, None] & code_v[None, :]
    return RefinedSurface(left, right, bottom, top, ref.with_control_points(pts),
                          code_mask, planar, gu, gv)
