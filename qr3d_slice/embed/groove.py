"""Step 5: grooving and the obscurance loop (§4.4 and §5).

The offset control points move along -k by d_ij.  Because every one of them
moves along the same k, the grooved patch is r(u, v) - D(u, v) k with the
scalar spline D = sum R_ij d_ij: grooving never moves a point sideways, so
the planar position of every surface sample is fixed and only its height
changes.  The loop therefore projects the height-field samples once and
then updates heights with one sparse product per step.

Global offsets deepen every offset point by l_m until N_lim (points with
W < ob_lim) reaches half of them; then `local_offsets` rounds deepen only
the points still at W >= ob_lim (the paper's N_offmax).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..bspline import BSplineSurface, basis_rows
from ..errors import QR3DError
from ..projection import project_along
from .frame import QRFrame
from .grid import CodeGrid
from .knots import CodeKnots
from .height_field import HeightField
from .obscurance import obscurance
from .refine import RefinedSurface

# d_max, the reach of rho (eq. 3).  Calibrated against the paper's Table 1
# (bench/bench_embed.py): with exact ray/surface hits, rho of a wall 0.6 mm
# away is ~0.5 for d_max of a few modules, and no groove depth ever gets
# W below Ob_lim ~ 0.15; only when rho(d) ~ 0 for every hit inside the code
# region (d_max >> the region) do the offset counts land within +-1 of the
# paper's (WAVE 0.14 -> 4, TABLET 0.15 -> 4, 0.18 -> 4, 0.20 -> 3).  W is
# then the cosine-weighted fraction of sky a grooved point sees: ambient
# occlusion by the code's own walls.  1 m is "unbounded" at part scale.
D_MAX_MM = 1000.0
N_RAYS = 64
FIELD_STEP = 1 / 8    # height-field spacing, in modules (walls are 0.1 module wide)
FIELD_MARGIN = 1.0    # modules of surface around code and buffer zone that may occlude


@dataclass
class Step:
    kind: str          # "global" or "local"
    n_lim: int
    percent: float


@dataclass
class GrooveResult:
    middle: BSplineSurface
    depth: np.ndarray            # (nu, nv) offset of every control point, mm
    offset_mask: np.ndarray      # (nu, nv)
    points: np.ndarray           # (N, 3) grooved offset points, frame coordinates
    w: np.ndarray                # (N,) final obscurance
    planar: np.ndarray           # (N, 2) their planar positions
    global_offsets: int
    local_offsets: int
    n_lim_global: float          # N_lim % after the global offsets
    n_lim_local: float | None    # N_lim % after the local ones (None: none asked)
    steps: list[Step] = field(default_factory=list)
    d_max: float = 0.0
    field: HeightField | None = None
    min_thickness: float = np.inf


class GrooveState:
    """The grooved middle patch as depths d_ij on its control points, with
    everything needed to re-evaluate the offset points and their W cheaply."""

    def __init__(self, surf: BSplineSurface, frame: QRFrame, grid: CodeGrid, ck: CodeKnots,
                 rs: RefinedSurface, *, d_max: float | None = None, n_rays: int = N_RAYS):
        self.frame, self.grid, self.rs = frame, grid, rs
        self.lm = grid.module_mm
        self.d_max = D_MAX_MM if d_max is None else d_max
        self.n_rays = n_rays
        mid = rs.middle
        self.shape = mid.shape
        self.mask = rs.code_mask & grid.offset_mask(rs.planar[..., 0], rs.planar[..., 1])
        if not self.mask.any():
            raise QR3DError(None, "qr.data", "the code has no offset points (no 2x2 dark cells)")
        iu, iv = np.nonzero(self.mask)
        self.flat = np.ravel_multi_index((iu, iv), self.shape)
        gu, gv = rs.greville_u[iu], rs.greville_v[iv]
        base = mid.derivatives(gu, gv, order=1)
        rot = frame.rotation
        self._r = frame.to_local(base[:, 0, 0])
        self._ru, self._rv = base[:, 1, 0] @ rot, base[:, 0, 1] @ rot
        self._b, self._bu, self._bv = basis_rows(mid, gu, gv, order=1)
        self._heights, self._hb, self._hidx = _field_samples(surf, frame, grid, mid, ck, self.lm)
        self._geometry = _field_geometry(grid, self.lm)[:3]
        self.d = np.zeros(self.shape[0] * self.shape[1])

    @property
    def n(self) -> int:
        return len(self.flat)

    def deepen(self, which: np.ndarray | None = None) -> None:
        """Offset all offset points (or those flagged) by one more l_m."""
        self.d[self.flat if which is None else self.flat[which]] += self.lm

    def field(self) -> HeightField:
        h = self._heights.copy()
        if self._hb is not None:
            h[self._hidx] -= self._hb @ self.d
        return HeightField(*self._geometry, h)

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Grooved offset points and their unit normals, frame coordinates."""
        k = np.array([0.0, 0.0, 1.0])
        pts = self._r - np.outer(self._b @ self.d, k)
        nrm = np.cross(self._ru - np.outer(self._bu @ self.d, k), self._rv - np.outer(self._bv @ self.d, k))
        return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)

    def obscurance(self) -> np.ndarray:
        pts, nrm = self.points()
        return obscurance(pts, nrm, self.field(), n_rays=self.n_rays, d_max=self.d_max)

    def grooved(self) -> BSplineSurface:
        mid = self.rs.middle
        depth = self.d.reshape(self.shape)[..., None]
        return mid.with_control_points(mid.control_points - depth * self.frame.k)


def groove(surface: BSplineSurface, frame: QRFrame, grid: CodeGrid, knots: CodeKnots,
           refined: RefinedSurface, *, ob_lim: float, max_offsets: int, local_offsets: int,
           thickness: Callable[[np.ndarray], np.ndarray] | None = None,
           d_max: float | None = None, n_rays: int = N_RAYS,
           progress: Callable[[str], None] | None = None,
           accept: Callable[[GrooveResult], bool] | None = None) -> GrooveResult:
    """Groove the code: global offsets of l_m until N_lim reaches half the
    offset points, then `local_offsets` rounds on the points still at
    W >= ob_lim (the paper).

    accept, if given, judges each finished groove (say: does the rendered
    code decode?).  While it says no, the loop goes on, one offset at a time:
    global ones up to max_offsets in all, then up to local_offsets more local
    rounds, and it fails when none is accepted within those limits."""
    st = GrooveState(surface, frame, grid, knots, refined, d_max=d_max, n_rays=n_rays)
    lm, n = st.lm, st.n
    say = progress or (lambda s: None)

    def check_thickness(why: str) -> float:
        if thickness is None:
            return np.inf
        pts, _ = st.points()
        left = thickness(frame.to_world(pts[:, 0], pts[:, 1], pts[:, 2]))
        if left.min() < lm:
            raise QR3DError(None, "qr.max_offsets", f"{why}: {st.d.max():.2f} mm deep, they leave "
                            f"{max(left.min(), 0):.2f} mm of material, less than one module "
                            f"({lm:g} mm); lower ob_lim or max_offsets, or move the code where "
                            "the part is thicker")
        return float(left.min())

    steps: list[Step] = []

    def step(kind: str, which=None, why: str = "the grooves would break through the part"):
        st.deepen(which)
        thick = check_thickness(why)
        w = st.obscurance()
        n_lim = int((w < ob_lim).sum())
        steps.append(Step(kind, n_lim, 100.0 * n_lim / n))
        say(f"{kind} offset {sum(s.kind == kind for s in steps)}: depth {st.d.max():.2f} mm, "
            f"N_lim {n_lim}/{n} ({100.0 * n_lim / n:.1f} %)")
        return w, n_lim, thick

    def result(w, thick, n_lim_global, n_lim_local) -> GrooveResult:
        n_global = sum(s.kind == "global" for s in steps)
        n_local = len(steps) - n_global
        pts, _ = st.points()
        return GrooveResult(st.grooved(), st.d.reshape(st.shape).copy(), st.mask, pts, w,
                            refined.planar[st.mask], n_global, n_local, n_lim_global,
                            n_lim_local, list(steps), st.d_max, st.field(), thick)

    while True:
        w, n_lim, thick = step("global")
        if n_lim >= 0.5 * n:
            break
        if len(steps) >= max_offsets:
            raise QR3DError(None, "qr.max_offsets", f"after {max_offsets} global offsets "
                            f"({max_offsets * lm:.2f} mm deep) only {n_lim} of {n} offset points "
                            f"({100 * n_lim / n:.1f} %) are darker than ob_lim = {ob_lim:g}; "
                            "half are needed: raise max_offsets or ob_lim")
    n_lim_global = 100.0 * n_lim / n
    for _ in range(local_offsets):
        still = w >= ob_lim
        if not still.any():
            break
        w, n_lim, thick = step("local", still)
    n_lim_local = 100.0 * n_lim / n if local_offsets else None
    res = result(w, thick, n_lim_global, n_lim_local)
    if accept is None:
        return res

    def verdict(r: GrooveResult) -> bool:
        ok = accept(r)
        say(f"check after {r.global_offsets} global + {r.local_offsets} local offsets: "
            f"{'readable' if ok else 'not readable'}")
        return ok

    why = "the code does not read before the grooves would break through the part"
    while not verdict(res):
        if res.global_offsets < max_offsets:
            w, n_lim, thick = step("global", why=why)
        elif res.local_offsets < local_offsets and (still := w >= ob_lim).any():
            w, n_lim, thick = step("local", still, why=why)
        else:
            raise QR3DError(None, "qr.max_offsets", f"the code does not read after "
                            f"{res.global_offsets} global and {res.local_offsets} local offsets: "
                            "raise qr.max_offsets or qr.local_offsets")
        # N_lim % after the global offsets while no local one is done, else after the local ones
        if steps[-1].kind == "global" and res.local_offsets == 0:
            n_lim_global = steps[-1].percent
        elif res.local_offsets or steps[-1].kind == "local":
            n_lim_local = steps[-1].percent
        res = result(w, thick, n_lim_global, n_lim_local)
    return res


def _field_geometry(grid: CodeGrid, lm: float):
    """The occluders: the code region (as the paper voxelises it) and a
    margin of one module, sampled every FIELD_STEP modules."""
    dx = FIELD_STEP * lm
    half = grid.half_extent + FIELD_MARGIN * lm
    n = int(np.ceil(2 * half / dx)) + 1
    x0 = -0.5 * (n - 1) * dx
    return x0, x0, dx, n


def _field_samples(surf, frame, grid, mid, ck, lm):
    """Heights of the ungrooved surface on the height-field grid, and the
    sparse basis of D at the samples that lie on the middle patch."""
    x0, y0, dx, n = _field_geometry(grid, lm)
    xs = x0 + dx * np.arange(n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    world = frame.to_world(gx, gy).reshape(-1, 3)
    heights = np.full(n * n, np.nan)
    (u0, u1), (v0, v1) = mid.domain
    start = ck.params_of(gx, gy)
    start = np.column_stack([np.clip(start[:, 0], u0, u1), np.clip(start[:, 1], v0, v1)])
    on_mid = project_along(mid, world, frame.k, start, strict=False, retry=False)
    ok = np.isfinite(on_mid.t)
    heights[ok] = frame.to_local(on_mid.point[ok])[:, 2]
    rest = ~ok
    if rest.any():
        on_surf = project_along(surf, world[rest], frame.k, np.clip(
            start[rest], [surf.domain[0][0], surf.domain[1][0]], [surf.domain[0][1], surf.domain[1][1]]),
            strict=False)
        good = np.isfinite(on_surf.t)
        idx = np.flatnonzero(rest)[good]
        heights[idx] = frame.to_local(on_surf.point[good])[:, 2]
    b = basis_rows(mid, on_mid.uv[ok, 0], on_mid.uv[ok, 1]) if ok.any() else None
    # (rows, cols) of the middle patch's samples in the (n, n) height array
    return heights.reshape(n, n), b, np.unravel_index(np.flatnonzero(ok), (n, n))
