"""What a camera above the code sees, from the geometry.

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

The camera (`render`) is orthographic, looking along -v where v is k tilted
by ``tilt_deg`` about the frame's x axis (towards -y, the code's bottom
edge).  Every pixel's ray is traced onto the height field (the embedding's
exact bilinear tracer); at the hit, the normal is the height field's
gradient and W is the obscurance with the embedding's model (same d_max,
same 64 Halton rays, eqs. (2)-(4)).  The intensity is

    I = albedo * (AMBIENT * W + DIRECT * max(0, n . v))

(ambient light occluded by the code's own walls, plus a little light from
the camera's direction), multiplied per channel by the material's colour.
Pixels whose ray misses the surface show the background.  Then the camera:
a Gaussian blur of 0.3 module and Gaussian noise of 0.02 (seeded, so a
check is reproducible).  8 pixels per module.

Per-module statistics (`Rendering.module_mean`) average the grey image over
the central 60 % of each module, located by where the pixel's ray hit the
surface (so they hold for a tilted view too); the contrast is the gap
between the darkest light module and the brightest dark one (positive: a
global threshold separates them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import QR3DError
from ..embed.frame import QRFrame
from ..embed.grid import CodeGrid
from ..embed.obscurance import HeightField, obscurance

PX_PER_MODULE = 8
FIELD_STEP = 1 / 8          # modules between height samples
QUIET_MODULES = 4           # the quiet zone the picture shows
MARGIN_MODULES = 5          # the height field: quiet zone + 1 module of occluders
BLUR_MODULES = 0.3          # camera blur, Gaussian sigma in modules
NOISE = 0.02                # camera noise, Gaussian sigma on [0, 1]
AMBIENT = 0.85
DIRECT = 0.15
BACKGROUND = 0.3            # what shows beyond the surface (a grey table)
CENTRAL = 0.6               # the part of a module averaged for its mean
PROJECT_TOL_MM = 1e-7       # Newton along -k: residual, and its iteration cap (the
PROJECT_ITER = 10           # starts are near; samples beyond a patch stop at the cap)
SMOOTH_TOL_MODULES = 0.02   # height off the interpolant of a smooth piece where W is interpolated

# Named materials (linear RGB reflectance); '#rrggbb' is accepted too.
MATERIALS = {
    "white": (1.0, 1.0, 1.0),
    "natural": (0.95, 0.92, 0.82),
    "grey": (0.6, 0.6, 0.6),
    "yellow": (1.0, 0.85, 0.1),
    "orange": (1.0, 0.5, 0.05),
    "red": (0.85, 0.1, 0.1),
    "green": (0.1, 0.6, 0.2),
    "blue": (0.1, 0.25, 0.8),
    "black": (0.08, 0.08, 0.08),
}


def material_rgb(name: str | None) -> np.ndarray:
    """RGB reflectance of a named material or '#rrggbb'; white by default."""
    if name is None:
        return np.ones(3)
    s = name.strip().lower()
    if s in MATERIALS:
        return np.array(MATERIALS[s])
    if s.startswith("#") and len(s) == 7:
        try:
            return np.array([int(s[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0
        except ValueError:
            pass
    raise QR3DError(None, "--material", f"unknown material colour {name!r}: use one of "
                    f"{', '.join(MATERIALS)} or #rrggbb")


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


# ---------------------------------------------------------------- scenes

def _frame_of(emb_doc: dict) -> QRFrame:
    try:
        vec = [np.asarray(emb_doc[k], float) for k in ("frame_origin", "frame_x", "frame_y", "frame_k")]
    except (KeyError, TypeError, ValueError):
        raise QR3DError(None, "qr.embedded", "the embedded part lacks its frame "
                        "(frame_origin, frame_x, frame_y, frame_k)") from None
    if any(v.shape != (3,) or not np.isfinite(v).all() for v in vec):
        raise QR3DError(None, "qr.embedded", "frame_origin/x/y/k must be 3 finite numbers each")
    return QRFrame(*vec)


def table_of_embedded(part) -> dict:
    """The Table 1 figures an embedded part file records (no time)."""
    e = part.qr.embedded
    return {"model": part.name, "modules": f"{e.get('modules')}x{e.get('modules')}",
            "ob_lim": part.qr.ob_lim, "global_offsets": e.get("global_offsets"),
            "n_lim_percent": e.get("n_lim_percent"), "n_offmax": part.qr.local_offsets,
            "n_lim_local_percent": e.get("n_lim_local_percent"), "time_s": None,
            "max_depth_mm": e.get("max_depth_mm")}


def scene_for_part(part, *, progress: Callable[[str], None] | None = None,
                   embed_kwargs: dict | None = None):
    """(Scene, Embedding or None): an un-embedded part is embedded first (in
    memory); an embedded one is rebuilt from its code patch and frame."""
    from ..part import CompositeSurface, surface_patches
    from ..embed.groove import D_MAX_MM, N_RAYS

    q = part.qr
    if q is None:
        raise QR3DError(None, "qr", "the part has no QR code to check")
    if q.embedded is None:
        from ..embed.pipeline import embed
        from ..embed.report import report_dict
        emb = embed(part, progress=progress, **(embed_kwargs or {}))
        rep = report_dict(emb, q.ob_lim, q.local_offsets, part.name, points=False)
        return scene_from_embedding(emb, q.data, name=part.name, report=rep), emb
    e = q.embedded
    frame = _frame_of(e)
    try:
        lm = float(e["module_mm"])
        n = int(e["modules"])
    except (KeyError, TypeError, ValueError):
        raise QR3DError(None, "qr.embedded", "the embedded part lacks module_mm / modules") from None
    grid = CodeGrid(q.matrix(), lm)
    if grid.n != n:
        raise QR3DError(None, "qr.embedded.modules", f"the code of qr.data has {grid.n} modules, "
                        f"the embedded one {n}")
    surf = part.surfaces[q.surface]
    patches = list(surface_patches(surf))
    if isinstance(surf, CompositeSurface):
        cp = e.get("code_patch", 2)
        if not isinstance(cp, int) or not 0 <= cp < len(patches):
            raise QR3DError(None, "qr.embedded.code_patch", f"no patch {cp!r} in surface {q.surface!r}")
    fld = field_from_patches(patches, frame, grid)
    d_max = float(e.get("d_max_mm") or D_MAX_MM)
    return Scene(grid, frame, fld, q.data, d_max, N_RAYS, part.name, "surface",
                 table_of_embedded(part)), None


def scene_from_embedding(emb, data: str, *, name: str = "", report: dict | None = None,
                         middle=None) -> Scene:
    """The scene of an Embedding (optionally with another grooved middle patch)."""
    from ..embed.groove import N_RAYS
    if middle is None:
        # the embedding's own field over the code, the ungrooved surface beyond
        # (grooving moves only the code's control points)
        fld = field_from_patches([emb.original], emb.frame, emb.grid, known=emb.grooves.field)
    else:
        fld = field_from_patches(emb.refined.patches(middle), emb.frame, emb.grid)
    return Scene(emb.grid, emb.frame, fld, data, emb.grooves.d_max or 1000.0, N_RAYS, name,
                 "surface", report)


def scene_from_gcode(scene: Scene, roads) -> Scene:
    """The same code, its height field from the printed roads."""
    fld = field_from_roads(roads, scene.frame, scene.grid, guess=scene.field)
    return Scene(scene.grid, scene.frame, fld, scene.data, scene.d_max, scene.n_rays,
                 scene.name, "gcode", scene.report)


# ---------------------------------------------------------------- the camera

@dataclass
class Rendering:
    rgb: np.ndarray            # (H, W, 3) uint8
    gray: np.ndarray           # (H, W) float in [0, 1], what the detectors see (x 255)
    hit: np.ndarray            # (H, W, 3) frame coordinates of the surface under each pixel (NaN: none)
    w: np.ndarray              # (H, W) obscurance at the hit (NaN: none)
    module_mean: np.ndarray    # (n, n) mean grey of each module's centre, [row, col]
    tilt_deg: float = 0.0
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def gray_u8(self) -> np.ndarray:
        return np.clip(np.round(255 * self.gray), 0, 255).astype(np.uint8)


def module_stats(grid: CodeGrid, mean: np.ndarray) -> dict:
    """Contrast figures from per-module means: the darkest light module, the
    brightest dark one, their gap, and the modules a mid threshold misreads."""
    dark = grid.matrix
    ok = np.isfinite(mean)
    light_min = float(np.nanmin(np.where(dark | ~ok, np.nan, mean))) if (~dark & ok).any() else np.nan
    dark_max = float(np.nanmax(np.where(~dark | ~ok, np.nan, mean))) if (dark & ok).any() else np.nan
    light_mean = float(np.nanmean(mean[~dark & ok])) if (~dark & ok).any() else np.nan
    dark_mean = float(np.nanmean(mean[dark & ok])) if (dark & ok).any() else np.nan
    thr = 0.5 * (light_mean + dark_mean)
    wrong = int(((mean < thr) != dark)[ok].sum()) + int((~ok).sum())
    return {"contrast": light_min - dark_max, "light_min": light_min, "dark_max": dark_max,
            "light_mean": light_mean, "dark_mean": dark_mean, "threshold": thr,
            "misread_modules": wrong}


def classify_modules(mean: np.ndarray) -> np.ndarray:
    """Dark (True) / light per module: Otsu's threshold on the module means."""
    v = np.sort(mean[np.isfinite(mean)])
    if v.size < 2:
        return np.zeros(mean.shape, bool)
    best, thr = -1.0, v[0]
    for i in range(1, v.size):
        a, b = v[:i], v[i:]
        s = a.size * b.size * (a.mean() - b.mean()) ** 2
        if s > best:
            best, thr = s, 0.5 * (v[i - 1] + v[i])
    return mean < thr


def adaptive_obscurance(hit: np.ndarray, nrm: np.ndarray, field: HeightField, *,
                        n_rays: int, d_max: float, tol: float) -> np.ndarray:
    """W per pixel, (H, W) from hits and normals (H, W, 3), NaN = no hit.

    W is traced exactly on every second pixel in both directions; a pixel in
    between takes the bilinear mean of its 4 coarse neighbours when they and
    it lie on one smooth piece of surface (its height within ``tol`` of their
    bilinear mean, all normals within ~8 degrees of its own), and is traced exactly otherwise (walls, edges,
    groove floors near walls).  On the examples about 40 % of the pixels are
    traced, with the same W to the Monte Carlo noise where interpolated.
    """
    nr, nc = hit.shape[:2]
    w = np.full((nr, nc), np.nan)
    ok = np.isfinite(hit[..., 2])
    rows = np.unique(np.r_[np.arange(0, nr, 2), nr - 1])
    cols = np.unique(np.r_[np.arange(0, nc, 2), nc - 1])
    coarse = np.zeros((nr, nc), bool)
    coarse[np.ix_(rows, cols)] = True
    exact = coarse & ok
    if exact.any():
        w[exact] = obscurance(hit[exact], nrm[exact], field, n_rays=n_rays, d_max=d_max)
    # the coarse cell of every pixel: rows[a] <= r <= rows[a + 1]
    a = np.clip(np.searchsorted(rows, np.arange(nr), side="right") - 1, 0, len(rows) - 2)
    b = np.clip(np.searchsorted(cols, np.arange(nc), side="right") - 1, 0, len(cols) - 2)
    r0, r1 = rows[a][:, None], rows[a + 1][:, None]
    c0, c1 = cols[b][None, :], cols[b + 1][None, :]
    fr = (np.arange(nr)[:, None] - r0) / np.maximum(r1 - r0, 1)
    fc = (np.arange(nc)[None, :] - c0) / np.maximum(c1 - c0, 1)
    corners = [(r0, c0), (r0, c1), (r1, c0), (r1, c1)]
    z = hit[..., 2]
    zc = np.stack([np.broadcast_to(z[rr, cc], (nr, nc)) for rr, cc in corners])
    nn = np.stack([np.broadcast_to(nrm[rr, cc], (nr, nc, 3)) for rr, cc in corners])
    wc = np.stack([np.broadcast_to(w[rr, cc], (nr, nc)) for rr, cc in corners])
    wt = np.stack([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc), fr * fc])
    with np.errstate(invalid="ignore"):
        smooth = (ok & np.isfinite(zc).all(axis=0) & np.isfinite(wc).all(axis=0)
                  & (np.abs((wt * zc).sum(axis=0) - z) < tol)
                  & ((nn * nrm[None]).sum(axis=-1).min(axis=0) > 0.99))
    interp = smooth & ~coarse
    w[interp] = (wt * np.nan_to_num(wc)).sum(axis=0)[interp]
    rest = ok & ~coarse & ~interp
    if rest.any():
        w[rest] = obscurance(hit[rest], nrm[rest], field, n_rays=n_rays, d_max=d_max)
    return w


def _minmod_diff(h: np.ndarray, dx: float, axis: int) -> np.ndarray:
    """Per sample, the one-sided difference of smaller magnitude (0 where they
    disagree in sign, or where a neighbour is missing): the slope of the
    sample's own side, so a wall does not tilt the normals of the flat
    samples at its foot and its top."""
    d = np.diff(h, axis=axis) / dx
    pad = [(0, 0), (0, 0)]
    pad[axis] = (1, 0)
    back = np.pad(d, pad, constant_values=np.nan)
    pad[axis] = (0, 1)
    fwd = np.pad(d, pad, constant_values=np.nan)
    back, fwd = np.nan_to_num(back, nan=0.0), np.nan_to_num(fwd, nan=0.0)
    return np.where(back * fwd > 0, np.where(np.abs(back) < np.abs(fwd), back, fwd), 0.0)


def field_gradient(h: np.ndarray, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """(dh/dx, dh/dy) of the samples, minmod-limited (see `_minmod_diff`)."""
    return _minmod_diff(h, dx, 0), _minmod_diff(h, dx, 1)


def render(scene: Scene, *, tilt_deg: float = 0.0, material: str | None = None,
           px_per_module: int = PX_PER_MODULE, blur_modules: float = BLUR_MODULES,
           noise: float = NOISE, seed: int = 0, ambient: float = AMBIENT, direct: float = DIRECT,
           background: float = BACKGROUND, quiet_modules: float = QUIET_MODULES) -> Rendering:
    import time

    from scipy.ndimage import gaussian_filter, map_coordinates

    from ..embed.trace_numba import first_hit_numba

    t0 = time.perf_counter()
    if not (np.isfinite(tilt_deg) and abs(tilt_deg) < 80):
        raise QR3DError(None, "--tilt", f"the view tilt must be within +-80 degrees, got {tilt_deg:g}")
    colour = material_rgb(material)
    g, fld = scene.grid, scene.field
    lm = g.module_mm
    pix = lm / px_per_module
    half = 0.5 * g.size_mm + quiet_modules * lm
    h = fld.heights
    if not np.isfinite(h).any():
        raise QR3DError(None, None, "no surface under the code")
    zlo, zhi = float(np.nanmin(h)), float(np.nanmax(h))
    t = np.radians(tilt_deg)
    v = np.array([0.0, -np.sin(t), np.cos(t)])          # towards the camera
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, np.cos(t), np.sin(t)])          # image up
    # image extent: the quiet square's corners at the field's height range
    b_ext = [y * np.cos(t) + z * np.sin(t) for y in (-half, half) for z in (zlo, zhi)]
    b_lo, b_hi = min(b_ext), max(b_ext)
    nc = int(round(2 * half / pix))
    nr = max(2, int(round((b_hi - b_lo) / pix)))
    a = -half + (np.arange(nc) + 0.5) * (2 * half / nc)
    b = b_hi - (np.arange(nr) + 0.5) * ((b_hi - b_lo) / nr)        # rows run down
    aa, bb = np.meshgrid(a, b)                                    # (nr, nc)
    reach = (zhi - zlo) + 2 * half + 10.0
    lift = zhi + reach
    orig = (aa[..., None] * ex + bb[..., None] * ey + lift * v).reshape(-1, 3)
    dirs = np.broadcast_to(-v, orig.shape).copy()
    th = first_hit_numba(fld, orig, dirs, 3 * reach + abs(zlo))
    hitm = np.isfinite(th)
    hit = np.full(orig.shape, np.nan)
    hit[hitm] = orig[hitm] + th[hitm, None] * dirs[hitm]
    # normals: the height field's gradient, bilinear at the hit
    gxh, gyh = field_gradient(h, fld.dx)
    ci = (hit[hitm, 0] - fld.x0) / fld.dx
    cj = (hit[hitm, 1] - fld.y0) / fld.dx
    nx = -map_coordinates(gxh, [ci, cj], order=1, mode="nearest")
    ny = -map_coordinates(gyh, [ci, cj], order=1, mode="nearest")
    nrm = np.column_stack([nx, ny, np.ones_like(nx)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nfull = np.full(orig.shape, np.nan)
    nfull[hitm] = nrm
    w = adaptive_obscurance(hit.reshape(nr, nc, 3), nfull.reshape(nr, nc, 3), fld,
                            n_rays=scene.n_rays, d_max=scene.d_max,
                            tol=SMOOTH_TOL_MODULES * lm).ravel()
    shade = np.full(len(orig), np.nan)
    shade[hitm] = ambient * w[hitm] + direct * np.clip(nrm @ v, 0, None)
    img = np.where(hitm[:, None], shade[:, None] * colour, background)
    img = img.reshape(nr, nc, 3)
    sigma = blur_modules * px_per_module
    if sigma > 0:
        img = np.stack([gaussian_filter(img[..., c], sigma, mode="nearest") for c in range(3)], -1)
    if noise > 0:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    img = np.clip(img, 0.0, 1.0)
    gray = img @ np.array([0.299, 0.587, 0.114])
    hit = hit.reshape(nr, nc, 3)
    # per-module means over each module's centre, located by the hit points
    mean = np.full((g.n, g.n), np.nan)
    hx, hy = hit[..., 0][hitm.reshape(nr, nc)], hit[..., 1][hitm.reshape(nr, nc)]
    fx = (hx + 0.5 * g.size_mm) / lm
    fy = (0.5 * g.size_mm - hy) / lm
    col, row = np.floor(fx).astype(int), np.floor(fy).astype(int)
    inner = ((np.abs(fx - col - 0.5) < 0.5 * CENTRAL) & (np.abs(fy - row - 0.5) < 0.5 * CENTRAL)
             & (row >= 0) & (row < g.n) & (col >= 0) & (col < g.n))
    key = row[inner] * g.n + col[inner]
    gv = gray[hitm.reshape(nr, nc)][inner]
    cnt = np.bincount(key, minlength=g.n * g.n)
    tot = np.bincount(key, weights=gv, minlength=g.n * g.n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan).reshape(g.n, g.n)
    rgb = np.clip(np.round(255 * img), 0, 255).astype(np.uint8)
    return Rendering(rgb, gray, hit, w.reshape(nr, nc), mean, float(tilt_deg),
                     time.perf_counter() - t0)


def png_bytes(r: Rendering) -> bytes:
    import io

    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(r.rgb).save(buf, format="PNG")
    return buf.getvalue()
