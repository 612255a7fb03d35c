"""Step 3: knot values for the 3D QR code (§4.2).

The (N_QR + 7)^2 grid points Gamma_i of the frame's plane are projected
along -k onto the surface (eq. 1).  Their parameters do not lie on
iso-parameter lines, so each column's knot is interpolated between the
column's minimum and maximum u: the first column (B) takes its minimum,
the last (E) its maximum, and the columns between blend linearly.  Rows
give the v knots alike.  The transient zone adds N_TZ uniform knot
intervals of width delta on each side (u_A = u_B - delta, u_F = u_E + delta).

The transient width.  The paper's delta = 0.004 is in the parameter units
of its [0, 1] surfaces, which span some 50-100 mm: a few tenths of a mm.
Here the width is in mm and scales with the feature being blended in, the
module: `transient_mm` = l_m by default, converted to parameter units by
the surface's speed |r_u| (|r_v|) at the code's edge.  A wider zone gives
the control net room to turn from the code's square grid to the surface's
own iso-lines (a rotated code needs it); a narrower one leaves more of the
surface untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bspline import BSplineSurface
from ..errors import QR3DError
from ..projection import closest_point, project_along
from .frame import QRFrame
from .grid import CodeGrid

N_TZ = 4   # knot intervals across the transient zone


@dataclass(frozen=True)
class CodeKnots:
    """Knot lines of the code in the carrying surface's parameters.

    `u` holds u_B .. u_E (N_QR + 7 values, increasing); `u_lines` the planar
    coordinate (along frame axis `axis_u`) of each of those columns.
    """

    u: np.ndarray
    v: np.ndarray
    u_lines: np.ndarray
    v_lines: np.ndarray
    axis_u: int            # 0: u runs along the frame's x; 1: along y
    u_span: tuple[float, float]   # (u_A, u_F)
    v_span: tuple[float, float]   # (v_G, v_L)
    u_transient: np.ndarray       # interior transient knots, both sides
    v_transient: np.ndarray
    grid_uv: np.ndarray           # (L, L, 2) projections, indexed [x line, y line]
    grid_points: np.ndarray       # (L, L, 3) the points Delta_i
    normal_turn_deg: float        # largest angle between k and the normal over the code
    quiet_mm: float               # the narrowest margin of surface around the code

    def params_of(self, x, y) -> np.ndarray:
        """(N, 2) parameters of planar points by the inverse knot -> line map,
        extended linearly beyond the code: a Newton start, not a projection."""
        a, b = (np.asarray(x, float), np.asarray(y, float))
        along_u, along_v = (a, b) if self.axis_u == 0 else (b, a)
        return np.column_stack([extrapolate(along_u.ravel(), self.u_lines, self.u),
                                extrapolate(along_v.ravel(), self.v_lines, self.v)])


class KnotsCross(QR3DError):
    """The code's knot lines, projected onto the surface, cross (the pipeline
    tells a STEP face's seam from a distorted surface)."""


def _initial_uv(surf: BSplineSurface, frame: QRFrame, uv0, pts: np.ndarray):
    """A linear start: uv0 + J^+ (P - origin); None at a pole (J singular)."""
    if frame.pole:
        return None
    d = surf.derivatives([uv0[0]], [uv0[1]], order=1)[0]
    jac = np.column_stack([d[1, 0], d[0, 1]])
    duv = np.linalg.lstsq(jac, (pts - frame.origin).T, rcond=None)[0].T
    (u0, u1), (v0, v1) = surf.domain
    return np.column_stack([np.clip(uv0[0] + duv[:, 0], u0, u1), np.clip(uv0[1] + duv[:, 1], v0, v1)])


def project_grid(surf: BSplineSurface, frame: QRFrame, uv0, xs, ys, *, name: str,
                 strict: bool = True):
    """Project the planar grid xs x ys along -k: (uv (nx, ny, 2), points)."""
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    gamma = frame.to_world(gx, gy).reshape(-1, 3)
    start = _initial_uv(surf, frame, uv0, gamma)
    try:
        res = project_along(surf, gamma, frame.k, start, strict=strict)
    except Exception as err:
        idx = getattr(err, "indices", None)
        if idx is None:
            raise
        miss = _miss_mm(surf, frame, gamma[idx])
        raise QR3DError(None, "qr.at", f"the code with its buffer and transient zones does not fit "
                        f"on surface {name!r}: it reaches {miss:.2f} mm beyond the surface's edge "
                        f"(seen along -k); move it inwards or make it smaller") from None
    shape = gx.shape
    return res.uv.reshape(*shape, 2), res.point.reshape(*shape, 3)


def _miss_mm(surf: BSplineSurface, frame: QRFrame, gamma: np.ndarray) -> float:
    """How far (in the frame's plane) points lie beyond the surface's edge."""
    near = closest_point(surf, gamma).point
    e = gamma - near
    e -= np.outer(e @ frame.k, frame.k)
    return float(np.linalg.norm(e, axis=1).max())


def code_knots(surf: BSplineSurface, frame: QRFrame, grid: CodeGrid, uv0, *, name: str,
               transient_mm: float | None = None, n_tz: int = N_TZ) -> CodeKnots:
    lines = grid.lines
    uv, pts = project_grid(surf, frame, uv0, lines, lines, name=name)
    c = len(lines) // 2
    u, v = uv[..., 0], uv[..., 1]
    # Which parameter follows which frame axis (a code may be turned by 90
    # degrees to the iso-lines, or follow them backwards).
    du_x, dv_x = u[-1, c] - u[0, c], v[-1, c] - v[0, c]
    du_y, dv_y = u[c, -1] - u[c, 0], v[c, -1] - v[c, 0]
    axis_u = 0 if abs(du_x * dv_y) >= abs(du_y * dv_x) else 1
    cols_u = u if axis_u == 0 else u.T          # [u column, along the column]
    rows_v = v.T if axis_u == 0 else v          # [v row, along the row]
    u_lines, v_lines = lines.copy(), lines.copy()
    if cols_u[-1].mean() < cols_u[0].mean():
        cols_u, u_lines = cols_u[::-1], u_lines[::-1]
    if rows_v[-1].mean() < rows_v[0].mean():
        rows_v, v_lines = rows_v[::-1], v_lines[::-1]
    ku = _blend_knots(cols_u)
    kv = _blend_knots(rows_v)
    if np.any(np.diff(ku) <= 0) or np.any(np.diff(kv) <= 0):
        raise KnotsCross(None, "qr.at", f"surface {name!r} is too distorted under the code: its "
                        "knot lines would cross (the iso-parameter lines turn too much across it)")

    width = grid.module_mm if transient_mm is None else transient_mm
    (ua, ub), (va, vb) = surf.domain
    vc, uc = kv[len(kv) // 2], ku[len(ku) // 2]
    su = np.linalg.norm(surf.derivatives([ku[0], ku[-1]], [vc, vc], 1)[:, 1, 0], axis=1)
    sv = np.linalg.norm(surf.derivatives([uc, uc], [kv[0], kv[-1]], 1)[:, 0, 1], axis=1)
    u_a, u_f = ku[0] - width / su[0], ku[-1] + width / su[1]
    v_g, v_l = kv[0] - width / sv[0], kv[-1] + width / sv[1]
    short = max((ua - u_a) * su[0], (u_f - ub) * su[1], (va - v_g) * sv[0], (v_l - vb) * sv[1])
    if short >= 0:
        raise QR3DError(None, "qr.at", f"the code with its buffer and transient zones is too close "
                        f"to the edge of surface {name!r}: it needs {short + 1e-3:.2f} mm more room")
    t = np.arange(1, n_tz) / n_tz
    u_tr = np.concatenate([u_a + (ku[0] - u_a) * t, ku[-1] + (u_f - ku[-1]) * t])
    v_tr = np.concatenate([v_g + (kv[0] - v_g) * t, kv[-1] + (v_l - kv[-1]) * t])

    normals = surf.normals(uv[..., 0].ravel(), uv[..., 1].ravel())
    turn = float(np.degrees(np.arccos(np.clip(normals @ frame.k, -1, 1))).max())
    if turn >= 89.0:
        raise QR3DError(None, "qr.at", f"surface {name!r} turns {turn:.0f} degrees away from the "
                        "code's axis k: the projection along -k does not reach it from outside")
    quiet = min((u_a - ua) * su[0], (ub - u_f) * su[1], (v_g - va) * sv[0], (vb - v_l) * sv[1])
    quiet += width + grid.buffer_mm
    return CodeKnots(ku, kv, u_lines, v_lines, axis_u, (u_a, u_f), (v_g, v_l), u_tr, v_tr,
                     uv, pts, turn, float(quiet))


def _blend_knots(cols: np.ndarray) -> np.ndarray:
    """u_k = (1 - s) min_k + s max_k, s running 0 -> 1 from column B to E."""
    s = np.arange(cols.shape[0]) / (cols.shape[0] - 1)
    return (1 - s) * cols.min(axis=1) + s * cols.max(axis=1)


def extrapolate(t: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """np.interp of t through (xs, ys), xs monotone either way, extended
    linearly past both ends (the knot <-> planar line maps)."""
    if xs[0] > xs[-1]:
        xs, ys = xs[::-1], ys[::-1]
    out = np.interp(t, xs, ys)
    lo, hi = t < xs[0], t > xs[-1]
    out[lo] = ys[0] + (t[lo] - xs[0]) * (ys[1] - ys[0]) / (xs[1] - xs[0])
    out[hi] = ys[-1] + (t[hi] - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2])
    return out
