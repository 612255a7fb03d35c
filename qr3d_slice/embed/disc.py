"""Steps 3-4 where the code sits on a pole: a disc-like cap (the puck's top).

Around a pole (an edge collapsed to a point, as at the centre of a disc
parametrised by radius and angle) the parameter lines fan out, and no
rectangle of parameters maps onto the code's square: the paper's knot grid
has nowhere to go.  Here the cap is re-netted instead, still as five
B-spline patches that tile it:

* the middle patch is a tensor B-spline over the frame's plane itself:
  u = x, v = y, with the code's knot lines (and the transient knots) as its
  knots, and control points at the projections along -k of their Greville
  points onto the cap -- the paper's Delta_i, on a grid that needs no
  rectification;
* four ring patches join the middle patch's edges to the cap's boundary
  curve, split exactly at the rays through the square's corners.  Each is
  cubic across, its inner and outer rows the two edges (refined to a
  common knot vector), its middle rows planar blends projected onto the cap.

The outer boundary is the cap's boundary curve exactly, so the cap still
meets its neighbours (one edge of theirs against several patch edges, the
T-junction the format allows).  On a flat cap the new net is exactly the
cap; on a curved one it is within the projection error of its net (checked
in the tests).  Everything after this -- grooving, obscurance -- is the
same as on the five-patch split of §4.3.
"""

from __future__ import annotations

import numpy as np

from ..bspline import BSplineSurface, greville, refine_knots
from ..errors import QR3DError
from ..projection import project_along
from .frame import QRFrame
from .grid import CodeGrid
from .knots import N_TZ, CodeKnots, project_grid
from .refine import RefinedSurface

Curve = tuple[np.ndarray, np.ndarray]   # (knots, homogeneous control points (n, 4))


def _edges(surf: BSplineSurface):
    """(name, knots, homogeneous row) of the four parameter edges."""
    pw = surf.homogeneous
    return [("u0", surf.knots_v, pw[0]), ("u1", surf.knots_v, pw[-1]),
            ("v0", surf.knots_u, pw[:, 0]), ("v1", surf.knots_u, pw[:, -1])]


def boundary_curve(surf: BSplineSurface, name: str) -> Curve:
    """The cap's one free edge: not collapsed (the pole), not a seam."""
    tol = 1e-9 * surf.scale
    edges = _edges(surf)
    pts = lambda row: row[:, :3] / row[:, 3:]
    collapsed = [np.ptp(pts(row), axis=0).max() <= tol for _, _, row in edges]
    seam = [False] * 4
    for a, b in ((0, 1), (2, 3)):
        ra, rb = edges[a][2], edges[b][2]
        if ra.shape == rb.shape and np.abs(ra - rb).max() <= tol:
            seam[a] = seam[b] = True
    free = [i for i in range(4) if not collapsed[i] and not seam[i]]
    if len(free) != 1 or sum(collapsed) != 1:
        raise QR3DError(None, "qr.at", f"the code's centre is at a pole of surface {name!r}, "
                        "which is embedded only into a disc-like cap (one edge collapsed to the "
                        "pole, one seam, one free boundary edge)")
    _, knots, row = edges[free[0]]
    return knots, row.copy()


def _curve_eval(knots: np.ndarray, pw: np.ndarray, t: np.ndarray, p: int) -> np.ndarray:
    from ..bspline import basis_matrix
    h = basis_matrix(knots, p, t)[0] @ pw
    return h[:, :3] / h[:, 3:]


def _split_curve(knots, pw, p, ts) -> list[Curve]:
    """Pieces of a clamped curve between the sorted interior parameters ts.

    A cut a hair from an interior knot (a corner's ray through a knot's
    point, as on a symmetric disc) is made at the knot: a cut beside it
    would leave a span of rounding-error length, which the pieces' knot
    vectors cannot be matched across.
    """
    inner = knots[p + 1:len(knots) - p - 1]
    if inner.size:
        ts = np.asarray(ts, dtype=float)
        near = np.abs(ts[:, None] - inner[None, :])
        j = near.argmin(axis=1)
        snap = near[np.arange(len(ts)), j] <= 1e-9 * (knots[-1] - knots[0])
        ts = np.where(snap, inner[j], ts)
    add = [t for t in ts for _ in range(p - int(np.count_nonzero(knots == t)))]
    k, q = refine_knots(knots, p, pw, np.array(add)) if add else (knots, pw)
    pieces, start_k, start_c = [], 0, 0
    for t in ts:
        i = int(np.searchsorted(k, t, side="left"))
        pieces.append((np.concatenate([[k[start_k]] * (start_k > 0), k[start_k:i + p], [t]]),
                       q[start_c:i]))
        start_k, start_c = i, i - 1
    pieces.append((np.concatenate([[k[start_k]] * (start_k > 0), k[start_k:]]), q[start_c:]))
    return pieces


def _join(a: Curve, b: Curve, p: int) -> Curve:
    """a then b (a's end is b's start), as one clamped curve, C0 at the joint."""
    ka, qa = a
    kb, qb = b
    qb = qb * (qa[-1, 3] / qb[0, 3])     # same weight at the joint: scaling a piece's weights is exact
    kb = kb - kb[0] + ka[-1]
    knots = np.concatenate([ka[:-1], kb[p + 1:]])
    return knots, np.concatenate([qa, qb[1:]])


def _normalise(c: Curve) -> Curve:
    k, q = c
    return (k - k[0]) / (k[-1] - k[0]), q


def _reverse(c: Curve) -> Curve:
    k, q = c
    return (k[0] + k[-1] - k[::-1]), q[::-1]


def _common_knots(a: Curve, b: Curve, p: int) -> tuple[Curve, Curve]:
    """Refine two curves on [0, 1] to one knot vector (the union)."""
    def missing(k_have, k_want):
        vals, counts = np.unique(k_want[p + 1:-p - 1], return_counts=True)
        out = []
        for x, c in zip(vals, counts):
            have = int(np.count_nonzero(np.isclose(k_have, x, rtol=0, atol=1e-14)))
            out += [x] * max(0, c - have)
        return np.array(out)
    ka, qa = a
    kb, qb = b
    ma, mb = missing(ka, kb), missing(kb, ka)
    if ma.size:
        ka, qa = refine_knots(ka, p, qa, ma)
    if mb.size:
        kb, qb = refine_knots(kb, p, qb, mb)
    return (ka, qa), (kb, qb)


def _corner_params(knots, pw, p, frame: QRFrame, corners: np.ndarray) -> np.ndarray:
    """Parameters where the boundary curve crosses the rays from the centre
    through the corners (in the frame's plane), by bracketing and bisection."""
    t = np.linspace(knots[0], knots[-1], 4001)
    xy = frame.to_local(_curve_eval(knots, pw, t, p))[:, :2]
    out = []
    for c in corners:
        cross = c[0] * xy[:, 1] - c[1] * xy[:, 0]
        ahead = xy @ c > 0
        idx = np.flatnonzero((np.sign(cross[:-1]) != np.sign(cross[1:])) & ahead[:-1])
        if idx.size == 0:
            raise QR3DError(None, "qr.at", "the cap's boundary does not go round the code's centre")
        lo, hi = t[idx[0]], t[idx[0] + 1]
        def f(s):
            x, y = frame.to_local(_curve_eval(knots, pw, np.array([s]), p))[0, :2]
            return float(c[0] * y - c[1] * x)
        flo = f(lo)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            fm = f(mid)
            if np.sign(fm) == np.sign(flo):
                lo, flo = mid, fm
            else:
                hi = mid
        out.append(0.5 * (lo + hi))
    return np.array(out)


def disc_refine(surf: BSplineSurface, frame: QRFrame, grid: CodeGrid, uv0, *, name: str,
                transient_mm: float | None = None) -> tuple[CodeKnots, RefinedSurface]:
    p, q = surf.degree
    if p != q:
        raise QR3DError(None, f"surfaces.{name}", "a code at a pole needs a cap of equal "
                        f"degrees in u and v, not {p} x {q}")
    # The ring patches are the transition to the cap; the middle patch needs
    # only a narrow transient band (as wide as the buffer zone) around the code.
    width = grid.buffer_mm if transient_mm is None else transient_mm
    lines = grid.lines
    h = grid.half_extent + width
    tr = np.arange(1, N_TZ) / N_TZ
    knots_in = np.concatenate([-h + (lines[0] + h) * tr, h - (h - lines[-1]) * tr[::-1]])
    inner = np.sort(np.concatenate([knots_in, lines]))
    kv = np.concatenate([[-h] * (p + 1), inner, [h] * (p + 1)])

    # The code's grid on the cap: its projection (for the report and checks).
    uv, pts = project_grid(surf, frame, uv0, lines, lines, name=name)
    normals = surf.normals(uv[..., 0].ravel(), uv[..., 1].ravel())
    turn = float(np.degrees(np.arccos(np.clip(normals @ frame.k, -1, 1))).max())

    g = greville(kv, p)
    gx, gy = np.meshgrid(g, g, indexing="ij")
    net = project_grid(surf, frame, uv0, g, g, name=name)[1]
    middle = BSplineSurface((p, p), kv, kv, net)

    # The boundary, split exactly at the rays through the square's corners.
    bk, bq = boundary_curve(surf, name)
    corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h]], float)   # SE, NE, NW, SW: CCW
    ts = _corner_params(bk, bq, p, frame, corners)
    order = [int(i) for i in np.argsort(ts)]
    pieces = _split_curve(bk, bq, p, list(ts[order]))
    # arcs[c]: the boundary from corner c to the next corner along the curve;
    # the last piece and the first run through the seam and are joined.
    arcs = {order[j]: pieces[j + 1] for j in range(3)}
    arcs[order[3]] = _join(pieces[-1], pieces[0], p)
    ccw = (order[1] - order[0]) % 4 == 1
    # The middle patch's edges, each from corner i to corner i + 1 (CCW).
    pw = middle.homogeneous
    edges = [(kv, pw[-1, :]), _reverse((kv, pw[:, -1])), _reverse((kv, pw[0, :])), (kv, pw[:, 0])]
    rings = []
    for i in range(4):
        arc = arcs[i] if ccw else _reverse(arcs[(i + 1) % 4])
        a, b = _common_knots(_normalise(edges[i]), _normalise(arc), p)
        inner_pts, outer_pts = a[1][:, :3] / a[1][:, 3:], b[1][:, :3] / b[1][:, 3:]
        rows = [a[1]]
        for s in (1 / 3, 2 / 3):
            hit = project_along(surf, (1 - s) * inner_pts + s * outer_pts, frame.k)
            rows.append(np.column_stack([hit.point, np.ones(len(hit.point))]))
        rows.append(b[1])
        ctrl = np.stack(rows, axis=1)                       # (along, across, 4)
        across = np.array([0, 0, 0, 0, 1, 1, 1, 1], float)
        rational = not np.allclose(ctrl[..., 3], 1.0)
        ring = BSplineSurface.from_homogeneous((p, 3), a[0], across, ctrl, rational)
        if ring.normals([0.5], [0.5])[0] @ frame.k < 0:     # outward, like the cap
            ring = BSplineSurface.from_homogeneous((p, 3), a[0][0] + a[0][-1] - a[0][::-1],
                                                   across, ctrl[::-1], rational)
        rings.append(ring)

    # The quiet zone: from the code's edge to the nearest point of the boundary.
    t = np.linspace(bk[0], bk[-1], 2001)
    rim = frame.to_local(_curve_eval(bk, bq, t, p))[:, :2]
    quiet = float(np.abs(rim).max(axis=1).min()) - 0.5 * grid.size_mm
    ck = CodeKnots(lines.copy(), lines.copy(), lines.copy(), lines.copy(), 0, (-h, h), (-h, h),
                   knots_in, knots_in, uv, pts, turn, quiet)
    code_1d = (g >= lines[0] - 1e-9) & (g <= lines[-1] + 1e-9)
    rs = RefinedSurface(left=rings[2], right=rings[0], bottom=rings[3], top=rings[1],
                        middle=middle, code_mask=code_1d[:, None] & code_1d[None, :],
                        planar=np.stack([gx, gy], axis=-1), greville_u=g, greville_v=g)
    return ck, rs
