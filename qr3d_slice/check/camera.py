"""What a camera above the code sees of a scene (`check.scene`).

The camera (`render`) is orthographic, looking along -v where v is k tilted
by ``tilt_deg`` about the frame's x axis (towards -y, the code's bottom
edge).  Every pixel's ray is traced onto the height field (the embedding's
exact bilinear tracer); at the hit, the normal is the height field's
gradient and W is the obscurance with the embedding's model (same d_max,
same 64 Halton rays, eqs. (2)-(4)).  The intensity is

    I = albedo * (AMBIENT * W + DIRECT * max(0, n . v))

(ambient light occluded by the code's own walls, plus a little light from
the camera's direction), multiplied per channel by the material's colour
(`MATERIALS`, `material_rgb`).  Pixels whose ray misses the surface show
the background.  Then the camera: a Gaussian blur of 0.3 module and
Gaussian noise of 0.02 (seeded, so a check is reproducible).  8 pixels per
module.

Per-module statistics (`Rendering.module_mean`) average the grey image over
the central 60 % of each module, located by where the pixel's ray hit the
surface (so they hold for a tilted view too); the contrast
(`module_stats`) is the gap between the darkest light module and the
brightest dark one (positive: a global threshold separates them).
`png_bytes`: the picture as a PNG.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import QR3DError
from ..embed.grid import CodeGrid
from ..embed.height_field import HeightField
from ..embed.obscurance import obscurance
from .scene import Scene

PX_PER_MODULE = 8
QUIET_MODULES = 4           # the quiet zone the picture shows
BLUR_MODULES = 0.3          # camera blur, Gaussian sigma in modules
NOISE = 0.02                # camera noise, Gaussian sigma on [0, 1]
AMBIENT = 0.85
DIRECT = 0.15
BACKGROUND = 0.3            # what shows beyond the surface (a grey table)
CENTRAL = 0.6               # the part of a module averaged for its mean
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
