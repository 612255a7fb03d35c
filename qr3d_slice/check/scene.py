"""The scene: what the check's camera looks at.

The scene is the code's surface as a height field z = h(x, y) in the 3D QR
frame (x right, y up, k = z out of the solid; seen from +k the code reads as
on paper), over the code, its quiet zone of 4 modules and a margin of one
more module of occluders, sampled every 1/8 module:

* from the surface (`field_from_patches`): the planar grid projected along
  -k onto every patch of the carrying surface (the grooved code patch and
  the four around it); beyond the surface the samples are NaN (nothing);
* from the print (`field_from_roads`): the top of the material laid down by
  the G-code's roads, `qr3d_slice.roads.top_height`, sampled on a machine
  raster and mapped into the frame.

`Scene` holds that field with the code (grid, frame, expected data) and the
obscurance model's d_max; `scene_from_gcode` gives a scene the printed
field.  The scenes of an embedding are built in `check.embedded`; the
camera that looks at a scene is `check.camera`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import QR3DError
from ..embed.frame import QRFrame
from ..embed.grid import CodeGrid
from ..embed.height_field import HeightField

FIELD_STEP = 1 / 8          # modules between height samples
MARGIN_MODULES = 5          # the height field: quiet zone + 1 module of occluders
PROJECT_TOL_MM = 1e-7       # Newton along -k: residual, and its iteration cap (the
PROJECT_ITER = 10           # starts are near; samples beyond a patch stop at the cap)


@dataclass
class Scene:
    """What is looked at: the code (grid, frame, expected data) and the height
    field of the surface around it, with the obscurance model's d_max."""
    grid: CodeGrid
    frame: QRFrame
    field: HeightField
    data: str
    d_max: float
    n_rays: int = 64
    name: str = ""
    source: str = "surface"            # "surface" or "gcode"
    report: dict | None = None         # Table 1 figures of the embedding


# ---------------------------------------------------------------- height fields

def field_geometry(grid: CodeGrid, margin_modules: float = MARGIN_MODULES,
                   step: float = FIELD_STEP) -> tuple[float, float, int]:
    """(x0, dx, n): the square raster x0 + i dx, i < n, in both x and y."""
    lm = grid.module_mm
    dx = step * lm
    half = 0.5 * grid.size_mm + margin_modules * lm
    n = int(np.ceil(2 * half / dx)) + 1
    return -0.5 * (n - 1) * dx, dx, n


def _patch_samples(p, per_span: int = 2, cap: int = 400):
    """A parametric grid on a patch: (u, v) flat arrays."""
    (u0, u1), (v0, v1) = p.domain
    nu = int(np.clip(per_span * len(np.unique(p.knots_u)), 8, cap))
    nv = int(np.clip(per_span * len(np.unique(p.knots_v)), 8, cap))
    uu, vv = np.meshgrid(np.linspace(u0, u1, nu), np.linspace(v0, v1, nv), indexing="ij")
    return uu.ravel(), vv.ravel()


def field_from_patches(patches, frame: QRFrame, grid: CodeGrid, *,
                       margin_modules: float = MARGIN_MODULES,
                       known: HeightField | None = None) -> HeightField:
    """The surface seen along -k: the planar raster projected onto every patch.

    Newton (projection.project_along) starts from the nearest of a dense
    parametric sample of the patches, seen along k; a point that does not
    land on its first patch tries the others from their own nearest sample.
    NaN where no patch lies under a sample.  ``known``: heights already
    sampled on the same lattice (the embedding's field over the code and a
    module around it), taken as they are; only the rest is projected.
    """
    from scipy.spatial import cKDTree

    from ..projection import project_along

    x0, dx, n = field_geometry(grid, margin_modules)
    if known is not None:
        # the lattice of the known samples, extended to cover at least the margin
        if abs(known.dx - dx) > 1e-9 * dx or abs(known.x0 - known.y0) > 1e-9 * dx \
                or known.shape[0] != known.shape[1]:
            raise ValueError("the known heights are not on a square lattice of step dx")
        m = max(0, int(np.ceil((known.x0 - x0) / dx - 1e-9)))
        x0, n = known.x0 - m * dx, known.shape[0] + 2 * m
    xs = x0 + dx * np.arange(n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    world = frame.to_world(gx, gy).reshape(-1, 3)
    trees, uvs = [], []
    for p in patches:
        u, v = _patch_samples(p)
        loc = frame.to_local(p.evaluate(u, v))
        trees.append(cKDTree(loc[:, :2]))
        uvs.append(np.column_stack([u, v]))
    heights = np.full((n, n), np.nan)
    todo = np.ones((n, n), bool)
    if known is not None:
        i0 = j0 = m
        heights[i0:i0 + known.shape[0], j0:j0 + known.shape[1]] = known.heights
        todo[i0:i0 + known.shape[0], j0:j0 + known.shape[1]] = False
    sel = np.flatnonzero(todo)
    heights, todo = heights.ravel(), todo.ravel()[sel]
    world = world[sel]
    pts = np.column_stack([gx.ravel()[sel], gy.ravel()[sel]])
    # every patch's nearest sample to every point: its distance orders the
    # patches tried, its parameters start Newton there
    nearest = [t.query(pts) for t in trees]
    dist = np.stack([d for d, _ in nearest])                    # (patches, N)
    near = np.stack([i for _, i in nearest])
    order = np.argsort(dist, axis=0)
    hs = np.full(len(pts), np.nan)
    for rank in range(len(patches)):
        for k, p in enumerate(patches):
            idx = np.flatnonzero(todo & (order[rank] == k))
            if not idx.size:
                continue
            r = project_along(p, world[idx], frame.k, uvs[k][near[k, idx]], strict=False,
                              retry=False, tol=PROJECT_TOL_MM, max_iter=PROJECT_ITER)
            ok = np.isfinite(r.t)
            hs[idx[ok]] = frame.to_local(r.point[ok])[:, 2]
            todo[idx[ok]] = False
        # a point far from every patch (beyond the surface) stops early
        todo &= dist[order[rank], np.arange(len(pts))] < 2 * grid.module_mm
        if not todo.any():
            break
    heights[sel] = hs
    return HeightField(x0, x0, dx, heights.reshape(n, n))


MAX_GCODE_TILT_DEG = 45.0   # the steepest code the print's top view can show


def field_from_roads(roads, frame: QRFrame, grid: CodeGrid, *, guess: HeightField | None = None,
                     margin_modules: float = MARGIN_MODULES, iterations: int = 3) -> HeightField:
    """The printed top, `roads.top_height` (machine coordinates, machine =
    part + roads.placement), resampled on the frame's raster.

    The print's top is a height field along machine Z; a frame sample (x, y)
    is the point of that top whose frame coordinates are (x, y, z): found by
    fixed-point iteration (exact in one step when k is machine Z).  NaN
    where nothing was printed.  ``guess``: the surface's field, the first
    guess of the heights and the lattice sampled (else `field_geometry`).
    """
    from ..roads import top_height

    tilt = float(np.degrees(np.arccos(np.clip(frame.k[2], -1.0, 1.0))))
    if tilt > MAX_GCODE_TILT_DEG:
        # the iteration moves along machine Z: past 45 degrees it no longer finds the
        # print's surface along k, and on a side it would render the surface's own guess
        raise QR3DError(None, None, f"the code faces {tilt:.0f} degrees away from up, and the "
                        f"G-code's print is seen from above (the top of its roads), which shows "
                        f"a code only up to {MAX_GCODE_TILT_DEG:g} degrees: check the part "
                        f"itself (without --from-gcode)")
    x0, dx, n = field_geometry(grid, margin_modules)
    if guess is not None:                 # its lattice (the surface's field)
        x0, dx, n = guess.x0, guess.dx, guess.shape[0]
    xs = x0 + dx * np.arange(n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    place = np.asarray(roads.placement or (0.0, 0.0, 0.0), float)
    z = np.zeros_like(gx) if guess is None else np.nan_to_num(guess.heights, nan=0.0)
    # the machine raster: the region's bounding box, with its z range and a cell to spare
    zl = (np.nanmin(z) - 5 * grid.module_mm, np.nanmax(z) + grid.module_mm)
    corners = np.array([frame.to_world(a, b, c) for a in (xs[0], xs[-1])
                        for b in (xs[0], xs[-1]) for c in zl]) + place
    lo, hi = corners[:, :2].min(axis=0) - 2 * dx, corners[:, :2].max(axis=0) + 2 * dx
    mnx, mny = (np.ceil((hi - lo) / dx).astype(int) + 1)
    raster = np.asarray(top_height(roads, float(lo[0]), float(lo[1]), dx, int(mnx), int(mny)), float)
    if raster.shape != (mnx, mny):
        raise QR3DError(None, None, f"top_height returned {raster.shape}, not ({mnx}, {mny})")
    if np.isfinite(raster).sum() < 4:
        raise QR3DError(None, None, "the G-code lays no material under the code")
    top = HeightField(float(lo[0]), float(lo[1]), dx, raster)
    h = np.full(gx.shape, np.nan)
    for _ in range(iterations):
        m = frame.to_world(gx, gy, z) + place
        zm = top.height(m[..., 0], m[..., 1])
        ok = np.isfinite(zm)
        m[..., 2] = zm
        loc = frame.to_local(m - place)
        h = np.where(ok, loc[..., 2], np.nan)
        z = np.where(ok, loc[..., 2], z)
    return HeightField(x0, x0, dx, h)


def scene_from_gcode(scene: Scene, roads) -> Scene:
    """The same code, its height field from the printed roads."""
    fld = field_from_roads(roads, scene.frame, scene.grid, guess=scene.field)
    return Scene(scene.grid, scene.frame, fld, scene.data, scene.d_max, scene.n_rays,
                 scene.name, "gcode", scene.report)
