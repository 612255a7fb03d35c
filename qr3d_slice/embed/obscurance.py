"""Obscurance W(P) of grooved points (the paper, section 5, eqs. (2)-(4)).

    W(P) = 1/pi  int_{hemisphere} rho(d(P, w)) cos(theta) dw          (2)

    rho(d) = 1 - ((1 + b)/(a d + 1)^2 - b)  for d <= d_max, 1 otherwise  (3)
    a = (sqrt((1 + b)/b) - 1)/d_max,  b = 0.1

    W(P) ~ 1/N sum_i rho(d_i),   cosine-weighted Halton directions      (4)

d(P, w) is the distance from P along w to the first hit on the surface
(infinite if none).  W = 1 means completely open; W = 0 fully occluded at
zero distance.  rho(0) = 0, rho(d_max) = 1, and rho is increasing in between
(an inverse-square fall-off of the occluder's shading, shifted by b so that
it reaches 1 at d_max and joins the constant 1 continuously).

What d_max means physically
---------------------------
d_max is the radius of the neighbourhood that shades P: a wall closer than
d_max along a ray darkens P, more the closer it is; anything farther away
(or no hit at all) counts as open sky, rho = 1.  It models ambient light that
reaches the groove floor after bouncing off distant geometry anyway, and it is
what makes W a *local* property: larger than the groove widths that are meant
to shade, smaller than the scale of the part's own curvature.  It also bounds
the work: no ray is traced past d_max.

Its scale matters more than it looks.  rho(d) <= 0.14 only for d <= 0.03
d_max, so a wall at distance d shades little unless d << d_max.  At the centre
of a one-module (1.2 mm) square pit, by quadrature (tests' reference):

    W at d_max =     3.6    6     12     24     48 mm
    depth 1.2 mm     0.73  0.61  0.47  0.37  0.31
    depth 4.8 mm     0.71  0.56  0.37  0.22  0.13

With d_max of a few module widths W stays above ~0.55 however deep the
groove, so the paper's Ob_lim = 0.14, reached after four offsets (4 l_m), is
consistent only with d_max of the order of tens of mm (~40-50 mm, the code's
size).  The caller must choose d_max and Ob_lim together.

Geometry: a height field in the QR frame
----------------------------------------
Near the code the (grooved) surface is a graph z = h(x, y) over the xy plane
of the 3D QR frame (k = z, grooves go along -k); material lies *below* it.
The caller samples it on a regular grid (`HeightField`); NaN samples mean "no
surface here".  Cell (i, j) spans [x0 + i dx, x0 + (i+1) dx] x [y0 + j dx,
y0 + (j+1) dx]; its surface is the bilinear interpolant of its 4 corner
samples, and a cell with any NaN corner is empty (never hit).  Outside the
grid there is no occluder.

Only *entering* crossings count: a hit is where the ray passes from above the
interpolated surface to below it (into the material).  A ray that starts a
hair below the interpolant -- the sampled surface deviates from the B-spline
by O(curvature dx^2), so a point on the true surface can lie just under it --
is not stopped at t = 0: it leaves the material and is traced on.  The origin
is moved by ``offset`` along the normal as usual.

Why the traversal is exact
--------------------------
The paper voxelises the surface and walks voxels with Amanatides & Woo's
algorithm; here the voxel column over each height-field cell is the voxel,
and the walk is the same 2-D DDA (Amanatides & Woo, "A fast voxel traversal
algorithm for ray tracing", 1987) over the cells of the xy grid: it visits,
in order of increasing t, exactly the cells whose closed square the ray's xy
projection meets, with the entry and exit parameters [t_in, t_out] of each.
Inside one cell the surface is h(u, v) = h00 + e u + f v + g u v with u, v
linear in t along the ray, so F(t) = z(t) - h(u(t), v(t)) is a *quadratic*
in t (the g u v term gives the t^2).  A quadratic has at most one root where
it decreases, F' = -sqrt(disc) < 0, which is solved in closed form (in the
cancellation-free form).  The first cell in traversal order that has such a
root in [t_in, t_out] holds the first hit.  Nothing is sampled and there is
no step size: the result is the exact first entering intersection with the
bilinear surface, to rounding.  The only approximation is the bilinear
interpolant itself versus the B-spline, O(curvature dx^2), which the caller
controls with dx.  Bilinear patches of neighbouring cells agree on their
shared edge, so the surface is continuous and no ray leaks between cells.

Exact prunings keep the walk short: a cell is solved only if the ray dips
below the cell's highest corner within it (the bilinear patch never exceeds
its corners; for a descending ray the lowest point in a cell is bounded by
its entry height minus |dz| times the longest possible stay); and a ray is
cut where it rises above the highest sample it can still reach (a rising ray
above everything in reach can no longer enter the material), the reach being
a window of maxima (a max-pyramid over radii 2^k - 1) centred on the middle
of the ray's remaining xy segment, refined three times as the cut shortens
the segment.  The compiled default (`first_hit_numba`) walks each ray in its
own loop.  In `first_hit` everything is vectorised over all N x n_rays rays:
each DDA step is one round of numpy operations over the still-active rays,
which are compacted as they finish; candidate cells are collected and solved in
batches every couple of steps (a ray may walk one cell past its hit; the
minimum over its solved cells is still its first hit).  Rays are walked in
chunks that fit the cache; the last few walking rays of each chunk are walked
again, from the start, together with those of the other chunks, so that the
long tail of grazing rays does not cost one round of numpy calls per cell for
a handful of rays.  There is no per-ray Python loop.

Degenerate case: a ray running exactly along the edge between a full cell and
an empty (NaN) one is given to the cell the grid coordinates round to.

Default n_rays = 64
-------------------
The same 64 Halton directions are used at every point (reproducible, no RNG).
Against the quadrature reference of the tests (slot floor, pit centre,
d_max = 3.6 mm) the 64-ray estimate is within 0.005 of W (1024 rays: 0.002,
4096: 0.0005); the embedding compares W with Ob_lim to decide whether to
groove deeper, and 64 rays resolve that decision at a fraction of the cost of
more.  Increase it for pictures of the obscurance map.

Three implementations
---------------------
* `first_hit_numba` (module `trace_numba`, the default of `ray_distances`
  and `obscurance`): the algorithm above compiled with numba as one loop per
  ray, rays in parallel over the cores.  A ray stops at its first hit, and a
  rising ray re-does its reach bound as it walks.  5-10x faster than numpy
  (bench/bench_obscurance.py): the embedding calls W several times on ~10^4
  points x 64 rays with an unbounded d_max, and each call must take well
  under 0.15 s.
* `first_hit`: the same algorithm vectorised in numpy over all rays (below):
  the second implementation, kept as the numba tracer's cross-check and as
  the description of the walk in array form (``tracer=first_hit``).
* `first_hit_bruteforce` and `obscurance_bruteforce`: the references for the
  tests and the benchmark, every ray against every cell, no traversal.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .halton import cosine_hemisphere, orthonormal_frames
from .trace_numba import first_hit_numba, obscurance_frames, trace_frames

__all__ = [
    "HeightField",
    "rho",
    "first_hit",
    "first_hit_numba",
    "first_hit_bruteforce",
    "ray_distances",
    "obscurance",
    "obscurance_bruteforce",
]

_STATS = None     # a dict here collects walk statistics (benchmarks)
_CHUNK = 1 << 14  # rays walked together: their state stays in L2
_COMPACT = 3      # compact the active rays once 1/_COMPACT of them are done
_FLUSH = 2        # solve the collected candidate cells every _FLUSH steps
_TAIL = 256       # a chunk hands its last _TAIL walking rays to a joint pass
_PAD = 2          # empty cells around the grid in the cell tables
_BIG = 1e300      # "never" for a crossing parameter, finite so that 0 * _BIG = 0


# --------------------------------------------------------------------------
# the height field
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class HeightField:
    """Heights z = h(x, y) sampled at (x0 + i dx, y0 + j dx): heights[i, j].

    ``heights`` is (nx, ny) with nx, ny >= 2; NaN = no surface (a cell with
    any NaN corner is empty).  The array is copied and frozen.
    """

    x0: float
    y0: float
    dx: float
    heights: np.ndarray

    def __post_init__(self):
        h = np.array(self.heights, dtype=float)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"heights must be (nx, ny) with nx, ny >= 2, got {h.shape}")
        if np.isinf(h).any():
            raise ValueError("heights must be finite or NaN")
        if not (np.isfinite(self.dx) and self.dx > 0):
            raise ValueError(f"dx must be positive, got {self.dx!r}")
        if not (np.isfinite(self.x0) and np.isfinite(self.y0)):
            raise ValueError("x0, y0 must be finite")
        h.setflags(write=False)
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "x0", float(self.x0))
        object.__setattr__(self, "y0", float(self.y0))
        object.__setattr__(self, "dx", float(self.dx))

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the sampled region."""
        nx, ny = self.shape
        return (self.x0, self.x0 + (nx - 1) * self.dx,
                self.y0, self.y0 + (ny - 1) * self.dx)

    @cached_property
    def _cells(self):
        """Per cell: bilinear coefficients and the highest corner.

        Cells are indexed on the grid padded by _PAD empty cells on each
        side, flat index (i+P)*(ny-1+2P) + (j+P) for cell (i, j): a ray that
        steps off the grid (rounding at the exit, and the one step a ray takes
        after it is done) lands in an empty cell, never in the next row.  coef[:, c] = (h00, e, f, g) with h(u, v) = h00 + e u + f v +
        g u v on the unit square; cmax[c] = -inf for empty cells.  Also the
        unpadded (nx-1, ny-1) cell maxima.
        """
        h = self.heights
        nx, ny = h.shape
        h00, h10, h01, h11 = h[:-1, :-1], h[1:, :-1], h[:-1, 1:], h[1:, 1:]
        P = _PAD
        coef = np.zeros((nx - 1 + 2 * P, ny - 1 + 2 * P, 4))
        coef[P:-P, P:-P] = np.stack([h00, h10 - h00, h01 - h00, h00 - h10 - h01 + h11],
                                    axis=-1)
        cmax = np.maximum(np.maximum(h00, h10), np.maximum(h01, h11))
        empty = np.isnan(cmax)
        cmax = np.where(empty, -np.inf, cmax)
        coef[P:-P, P:-P][empty] = 0.0
        cmax_pad = np.full(coef.shape[:2], -np.inf)
        cmax_pad[P:-P, P:-P] = cmax
        return np.ascontiguousarray(coef.reshape(-1, 4).T), cmax_pad.ravel(), cmax

    @cached_property
    def _pyramid(self) -> list:
        """Level 0 of `_max_levels`: the cell maxima, float32 rounded up."""
        cmax = self._cells[2]
        c32 = cmax.astype(np.float32)
        low = c32.astype(np.float64) < cmax
        c32[low] = np.nextafter(c32[low], np.float32(np.inf))
        return [c32]

    def _max_levels(self, k_max: int) -> np.ndarray:
        """Maxima of the cell maxima over Chebyshev radii r_k = 2^k - 1, k <= k_max.

        levels[k, i, j] >= the highest corner of every cell within r_k cells
        of cell (i, j) (float32, rounded up: conservative).  Built lazily by
        doubling: the radius-r_k maxima at offsets -(r_k+1), 0, r_k+1 along
        each axis cover radius 2 r_k + 1.
        """
        levels = self._pyramid
        while len(levels) <= k_max:
            w = levels[-1]
            s = 2 ** (len(levels) - 1)  # r_k + 1
            for ax in (0, 1):
                src = w
                w = src.copy()
                a = [slice(None)] * 2
                b = [slice(None)] * 2
                a[ax], b[ax] = slice(s, None), slice(None, -s)
                if s < src.shape[ax]:
                    np.maximum(w[tuple(a)], src[tuple(b)], out=w[tuple(a)])
                    np.maximum(w[tuple(b)], src[tuple(a)], out=w[tuple(b)])
            levels.append(w)
        return levels

    def height(self, x, y) -> np.ndarray:
        """The bilinear surface at (x, y); NaN outside the grid or in empty cells."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        nx, ny = self.shape
        gx = (x - self.x0) / self.dx
        gy = (y - self.y0) / self.dx
        inside = (gx >= 0) & (gx <= nx - 1) & (gy >= 0) & (gy <= ny - 1)
        ix = np.clip(np.floor(np.where(inside, gx, 0)), 0, nx - 2).astype(np.int64)
        iy = np.clip(np.floor(np.where(inside, gy, 0)), 0, ny - 2).astype(np.int64)
        coef, cmax, _ = self._cells
        c = (ix + _PAD) * (ny - 1 + 2 * _PAD) + (iy + _PAD)
        u, v = gx - ix, gy - iy
        h00, e, f, g = coef[:, c]
        z = h00 + e * u + f * v + g * u * v
        return np.where(inside & np.isfinite(cmax[c]), z, np.nan)


# --------------------------------------------------------------------------
# rho and the estimate
# --------------------------------------------------------------------------

def _check_rho_args(d_max: float, b: float) -> None:
    if not (np.isfinite(d_max) and d_max > 0):
        raise ValueError(f"d_max must be positive and finite, got {d_max!r}")
    if not (np.isfinite(b) and b > 0):
        raise ValueError(f"b must be positive, got {b!r}")


def rho(d, d_max: float, b: float = 0.1) -> np.ndarray:
    """Eq. (3): 0 at d = 0, 1 at d = d_max and beyond (and for misses, d = inf)."""
    _check_rho_args(d_max, b)
    d = np.asarray(d, dtype=float)
    a = (np.sqrt((1.0 + b) / b) - 1.0) / d_max
    near = d <= d_max
    val = 1.0 - ((1.0 + b) / (a * np.where(near, d, 0.0) + 1.0) ** 2 - b)
    return np.where(near, np.clip(val, 0.0, 1.0), 1.0)


def _vector_pair(a, b, names: str, n: str):
    """Two finite (n, 3) float arrays of the same shape, or a ValueError."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or b.shape != a.shape:
        raise ValueError(f"{names} must both be ({n}, 3), got {a.shape}, {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError(f"{names} must be finite")
    return a, b


def _check_rays(points, normals):
    p, n = _vector_pair(points, normals, "points and normals", "N")
    length = np.linalg.norm(n, axis=1)
    if p.shape[0] and length.min() < 1e-12:
        raise ValueError("normals must be non-zero")
    return p, n / length[:, None]


def _halton_frames(points, normals, n_rays, offset):
    """The rays of eq. (4) as origins (N, 3), frames t, b, n (N, 3) each and
    the local cosine-weighted Halton pattern (n_rays, 3)."""
    if int(n_rays) != n_rays or n_rays < 1:
        raise ValueError(f"n_rays must be a positive integer, got {n_rays!r}")
    if not (np.isfinite(offset) and offset >= 0):
        raise ValueError(f"offset must be finite and >= 0, got {offset!r}")
    p, n = _check_rays(points, normals)
    t, b, n = orthonormal_frames(n)
    return p + offset * n, t, b, n, cosine_hemisphere(int(n_rays))


def _halton_rays(points, normals, n_rays, offset):
    """The rays of eq. (4): origins and directions as six flat (N*n_rays,) arrays.

    Ray k of point i is entry i*n_rays + k; the directions are those of
    `halton.hemisphere_directions`, built component by component (the
    compiled default builds the same, to the bit, inside its loop).
    """
    o, t, b, n, loc = _halton_frames(points, normals, n_rays, offset)
    lx, ly, lz = loc.T
    dirs = [(lx * t[:, k:k + 1] + ly * b[:, k:k + 1] + lz * n[:, k:k + 1]).ravel()
            for k in range(3)]
    orgs = [np.repeat(o[:, k], loc.shape[0]) for k in range(3)]
    return orgs, dirs, o.shape[0], loc.shape[0]


def ray_distances(points, normals, field: HeightField, *, n_rays: int = 64,
                  d_max: float, offset: float = 1e-6, tracer=None) -> np.ndarray:
    """Distances to the first hit of the n_rays Halton rays of each point: (N, n_rays).

    Rays start at P + offset n; a ray with no hit within d_max gets inf.
    ``tracer`` (default: the compiled `first_hit_numba`) is called as
    tracer(field, origins, dirs, d_max) with (M, 3) arrays; `first_hit` and
    `first_hit_bruteforce` are the others.
    """
    if not (np.isfinite(d_max) and d_max > 0):
        raise ValueError(f"d_max must be positive and finite, got {d_max!r}")
    if tracer is None or tracer is first_hit_numba:
        # the rays are built inside the compiled loop, from the frames
        return trace_frames(field, *_halton_frames(points, normals, n_rays, offset),
                            float(d_max))
    orgs, dirs, n_pts, n_rays = _halton_rays(points, normals, n_rays, offset)
    if tracer is first_hit:
        d = _trace(field, *orgs, *dirs, float(d_max))
    else:
        d = tracer(field, np.stack(orgs, axis=1), np.stack(dirs, axis=1), d_max)
    return np.asarray(d, dtype=float).reshape(n_pts, n_rays)


def obscurance(points, normals, field: HeightField, *, n_rays: int = 64,
               d_max: float, b: float = 0.1, offset: float = 1e-6) -> np.ndarray:
    """W(P) of eq. (4) at each point: (N,).  Frame coordinates throughout.

    points, normals: (N, 3) in the frame of ``field`` (normals need not be
    unit; they orient the hemisphere).  d_max, b: eq. (3).  offset: the rays
    start at P + offset * n.  The compiled loop applies rho ray by ray
    (`trace_numba.obscurance_frames`): the mean of `rho` over
    `ray_distances`, without the (N, n_rays) distances.
    """
    _check_rho_args(d_max, b)
    return obscurance_frames(field, *_halton_frames(points, normals, n_rays, offset),
                             float(d_max), float(b))


def obscurance_bruteforce(points, normals, field: HeightField, *, n_rays: int = 64,
                          d_max: float, b: float = 0.1, offset: float = 1e-6) -> np.ndarray:
    """`obscurance` with every ray tested against every cell it could touch (slow)."""
    d = ray_distances(points, normals, field, n_rays=n_rays, d_max=d_max, offset=offset,
                      tracer=first_hit_bruteforce)
    return rho(d, d_max, b).mean(axis=1)


# --------------------------------------------------------------------------
# the traversal
# --------------------------------------------------------------------------

def _check_trace_args(origins, dirs, t_max):
    o, d = _vector_pair(origins, dirs, "origins and dirs", "M")
    if not (np.isfinite(t_max) and t_max >= 0):
        raise ValueError(f"t_max must be finite and >= 0, got {t_max!r}")
    return o, d


def first_hit(field: HeightField, origins, dirs, t_max: float) -> np.ndarray:
    """Ray parameter t of the first entering hit in [0, t_max], inf if none: (M,).

    Rays o + t d, (M, 3) each (d unit for t to be a distance).  Amanatides-Woo
    2-D DDA over the cells with the exact bilinear test per cell; see the
    module docstring.  The numpy implementation; `first_hit_numba` is the
    same compiled (and the default of `ray_distances`).
    """
    o, d = _check_trace_args(origins, dirs, t_max)
    cols = [np.ascontiguousarray(a[:, k]) for a in (o, d) for k in range(3)]
    return _trace(field, *cols, float(t_max))


def _trace(field, ox, oy, oz, vx, vy, vz, t_max):
    m = ox.shape[0]
    out = np.full(m, np.inf)
    cmax2 = field._cells[2]
    if m == 0 or not np.isfinite(cmax2).any():
        return out
    # Chunks stop walking once few rays are left (a long tail of numpy calls
    # on a handful of rays); the stragglers of all chunks are walked again,
    # from the start, together.
    rest = np.arange(m)
    while rest.size:
        tail = _TAIL if rest.size > _CHUNK else 0
        left = []
        for s in range(0, rest.size, _CHUNK):
            idx = rest[s:s + _CHUNK]
            res, unfinished = _walk(field, ox[idx], oy[idx], oz[idx], vx[idx], vy[idx],
                                    vz[idx], t_max, tail)
            out[idx] = res
            left.append(idx[unfinished])
        rest = np.concatenate(left)
    return out


def _walk(field, ox, oy, oz, vx, vy, vz, t_max, tail=0):
    """Trace one chunk of rays: (t of the first entering hit or inf, unfinished).

    With tail > 0 the walk stops once at most tail rays are still walking;
    their indices are returned as unfinished (their t is not final).
    """
    coef, cmax, _ = field._cells
    nx, ny = field.shape
    nxc, nyc = nx - 1, ny - 1
    nyp = nyc + 2 * _PAD  # row stride of the padded cell arrays
    inv = 1.0 / field.dx
    m = ox.shape[0]
    result = np.full(m, np.inf)

    # grid units in xy (cell (i, j) = [i, i+1] x [j, j+1]), world units in z
    ogx = (ox - field.x0) * inv
    ogy = (oy - field.y0) * inv
    gdx = vx * inv
    gdy = vy * inv
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # clip to the grid box [0, nxc] x [0, nyc] and to [0, t_max]
        t0 = np.zeros(m)
        t1 = np.full(m, t_max)
        for og, gd, hi in ((ogx, gdx, nxc), (ogy, gdy, nyc)):
            ig = 1.0 / gd
            ta = -og * ig
            tb = (hi - og) * ig
            lo = np.fmin(ta, tb)
            up = np.fmax(ta, tb)
            still = np.flatnonzero(gd == 0.0)
            if still.size:  # parallel to the axis: inside the slab or not
                within = (og[still] >= 0.0) & (og[still] <= hi)
                lo[still] = np.where(within, -np.inf, np.inf)
                up[still] = np.where(within, np.inf, -np.inf)
            np.maximum(t0, lo, out=t0)
            np.minimum(t1, up, out=t1)
        # clip to where the ray can be below the highest sample it can reach:
        # a window about the middle of its xy segment [t0, t1] covers it; the
        # cut shortens the segment, so the next window is smaller (3 rounds)
        dead = ~(t0 <= t1)
        rising = vz > 0.0
        all_rising = bool(rising.all())
        top = int(np.ceil(np.log2(min(t_max * float(np.sqrt((gdx * gdx + gdy * gdy).max())),
                                      float(max(nxc, nyc))) + 4.0)))
        levels = field._max_levels(top)
        for _ in range(3):
            tb_ = np.where(dead, 0.0, t1)
            ta_ = np.where(dead, 0.0, t0)
            xa, xb = ogx + ta_ * gdx, ogx + tb_ * gdx
            ya, yb = ogy + ta_ * gdy, ogy + tb_ * gdy
            reach = np.maximum(np.abs(xb - xa), np.abs(yb - ya)) * 0.5 + 2.0
            k = np.minimum(np.ceil(np.log2(reach + 1.0)), top).astype(np.intp)
            cx = np.clip(np.floor((xa + xb) * 0.5), 0, nxc - 1).astype(np.intp)
            cy = np.clip(np.floor((ya + yb) * 0.5), 0, nyc - 1).astype(np.intp)
            bound = np.empty(m)
            for kk in np.unique(k):
                sel = np.flatnonzero(k == kk)
                bound[sel] = levels[kk][cx[sel], cy[sel]]
            tz = (bound - oz) / vz
            if all_rising:
                np.minimum(t1, tz, out=t1)
            else:
                t1 = np.where(rising, np.minimum(t1, tz), t1)
                t0 = np.where(vz < 0.0, np.maximum(t0, tz), t0)
                t1 = np.where((vz == 0.0) & (oz >= bound), -np.inf, t1)
            dead |= ~(t0 <= t1)
    none = np.zeros(0, dtype=np.intp)
    live = np.flatnonzero(t0 <= t1)
    if live.size == 0:
        return result, none
    if live.size < m:
        ogx, ogy, oz, gdx, gdy, dz, t0, t1 = (
            a[live] for a in (ogx, ogy, oz, gdx, gdy, vz, t0, t1))
    else:
        dz = vz
    n = live.size

    # Amanatides-Woo initialisation: start cell, first crossings, deltas.
    # _BIG (finite, so that 0 * _BIG = 0) stands for "never" on an axis the
    # ray does not move along.
    movx, movy = gdx != 0.0, gdy != 0.0
    with np.errstate(divide="ignore"):
        invx = 1.0 / gdx
        invy = 1.0 / gdy
    ix = np.clip(np.floor(ogx + t0 * gdx), 0, nxc - 1)
    iy = np.clip(np.floor(ogy + t0 * gdy), 0, nyc - 1)
    with np.errstate(invalid="ignore"):
        tmx = (ix + (gdx > 0) - ogx) * invx
        tmy = (iy + (gdy > 0) - ogy) * invy
    tdx = np.abs(invx)
    tdy = np.abs(invy)
    for mov, tm, td in ((movx, tmx, tdx), (movy, tmy, tdy)):
        still = np.flatnonzero(~mov)
        tm[still] = _BIG
        td[still] = _BIG
    # lowest z of the ray in a cell >= z(entry) + min(dz, 0) * (longest stay)
    zoff = oz + np.minimum(dz, 0.0) * np.minimum(np.minimum(tdx, tdy), t1 - t0)
    cell = (ix.astype(np.intp) + _PAD) * nyp + (iy.astype(np.intp) + _PAD)
    dcx = np.sign(gdx).astype(np.intp) * nyp
    dcy = np.sign(gdy).astype(np.intp)
    R = np.stack([ogx, ogy, oz, gdx, gdy, dz])  # per-ray rows of the exact test

    # The walk.  State rows are compacted together as rays finish.  A cell
    # whose highest corner the ray does not get below cannot hold a hit; the
    # others are collected and solved exactly every _FLUSH steps (a ray may
    # walk a cell past its hit meanwhile: the minimum over its solved cells
    # is still its first hit).  The step is arithmetic on the 0/1 mask:
    # np.where and masked ufuncs mispredict on random masks, ~10x slower.
    F = np.stack([t0, tmx, tmy, tdx, tdy, t1, zoff, dz])
    I = np.stack([cell, dcx - dcy, dcy, np.arange(n, dtype=np.intp)])
    best = np.full(n, np.inf)
    eps = 1e-10
    pend = []
    it = 0
    while True:
        tc, tmx, tmy, tdx, tdy, tend, zoff, dz = F
        cell, ddc, dcy, rid = I
        z = tc * dz
        z += zoff
        ci = np.flatnonzero(z < np.take(cmax, cell))
        if ci.size:  # (ray, cell, entry, exit)
            pend.append((rid[ci], cell[ci], tc[ci], np.minimum(tmx[ci], tmy[ci])))
        np.minimum(tmx, tmy, out=tc)  # exit of this cell = entry of the next
        done = tc >= tend
        it += 1
        if pend and it % _FLUSH == 0 or done.all():
            if pend:
                r, c, ta, tb = (np.concatenate(x) for x in zip(*pend))
                pend = []
                hit, th = _solve_cells(R, r, c, ta, np.minimum(tb, t_max), coef, nyp, eps)
                if hit.any():
                    np.minimum.at(best, r[hit], th[hit])
                    done |= np.isfinite(np.take(best, rid))
        nd = int(np.count_nonzero(done))
        if _STATS is not None:
            _STATS["iters"] += 1
            _STATS["steps"] += done.size
            _STATS["cand"] += ci.size
        if nd == done.size:
            break
        if tail and done.size - nd <= tail and not pend:
            result[live] = best
            return result, live[rid[~done & ~np.isfinite(np.take(best, rid))]]
        # step to the x neighbour where the x boundary comes first, else y
        mx = tmx < tmy
        mf = mx.astype(np.float64)
        tmx += mf * tdx
        tmy += tdy
        mf *= tdy
        tmy -= mf
        cell += dcy
        cell += mx * ddc
        if nd:
            if _COMPACT * nd >= done.size:
                keep = np.flatnonzero(~done)
                F = F[:, keep]
                I = I[:, keep]
            else:  # park them: no candidates, no moves, done for good
                dd = np.flatnonzero(done)
                zoff[dd] = np.inf
                tend[dd] = -np.inf
                ddc[dd] = 0
                dcy[dd] = 0
    result[live] = best
    return result, none


def _solve_cells(R, r, c, tin, tout, coef, nyp, eps):
    """Exact first entering root of ray r in cell c on its interval [tin, tout].

    c is the padded flat cell index.  On the interval, F(t) = z(t) - h(u(t),
    v(t)) is quadratic; its only root with F' < 0 is taken in the
    cancellation-free form.  Returns (hit mask, t).
    """
    ogx, ogy, oz, gdx, gdy, dz = np.take(R, r, axis=1)
    cx = c // nyp
    u0 = ogx + tin * gdx - (cx - _PAD)  # local coordinates of the entry point
    v0 = ogy + tin * gdy - (c - cx * nyp - _PAD)
    h00 = np.take(coef[0], c)
    ce = np.take(coef[1], c)
    cf = np.take(coef[2], c)
    cg = np.take(coef[3], c)
    fu = cf + cg * u0  # dh/dv at the entry
    C = (oz + tin * dz) - (h00 + ce * u0 + fu * v0)
    B = dz - (ce + cg * v0) * gdx - fu * gdy
    A = -cg * gdx * gdy
    disc = B * B - 4.0 * A * C
    sq = np.sqrt(np.maximum(disc, 0.0))
    neg = np.signbit(B)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = -0.5 * (B + np.where(neg, -sq, sq))
        s_in = np.where(neg, C / q, q / A)  # the root with F' = -sqrt(disc)
        hit = (disc > 0.0) & (s_in >= -eps) & (s_in <= (tout - tin) + eps)
    return hit, np.maximum(tin + s_in, 0.0)


# --------------------------------------------------------------------------
# the brute-force reference
# --------------------------------------------------------------------------

def first_hit_bruteforce(field: HeightField, origins, dirs, t_max: float) -> np.ndarray:
    """`first_hit` by testing each ray against every cell it could touch (reference).

    Independent of the traversal: for each ray, every cell of the grid that
    meets the xy bounding box of its segment [0, t_max] is tested (a Python
    loop over the rays); the ray's parameter interval over each cell square
    comes from a slab test, the entering root of the cell's bilinear patch
    from the plain quadratic formula in the global parameter, polished by
    Newton steps; the smallest such root is the hit.  For tests and the
    benchmark only.
    """
    o, d = _check_trace_args(origins, dirs, t_max)
    h = field.heights
    nx, ny = h.shape
    dx = field.dx
    t_max = float(t_max)
    out = np.full(o.shape[0], np.inf)
    tol = 1e-9 * dx

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(o.shape[0]):
            (ox, oy, oz), (vx, vy, vz) = o[k], d[k]
            xs = sorted(((ox - field.x0) / dx, (ox + t_max * vx - field.x0) / dx))
            ys = sorted(((oy - field.y0) / dx, (oy + t_max * vy - field.y0) / dx))
            i_lo, i_hi = max(int(np.floor(xs[0])) - 1, 0), min(int(np.floor(xs[1])) + 1, nx - 2)
            j_lo, j_hi = max(int(np.floor(ys[0])) - 1, 0), min(int(np.floor(ys[1])) + 1, ny - 2)
            if i_lo > i_hi or j_lo > j_hi:
                continue
            I, J = np.meshgrid(np.arange(i_lo, i_hi + 1), np.arange(j_lo, j_hi + 1),
                               indexing="ij")
            I, J = I.ravel(), J.ravel()
            a00, a10, a01, a11 = h[I, J], h[I + 1, J], h[I, J + 1], h[I + 1, J + 1]
            keep = np.isfinite(a00 + a10 + a01 + a11)
            if not keep.any():
                continue
            I, J, a00, a10, a01, a11 = (q[keep] for q in (I, J, a00, a10, a01, a11))
            xa = field.x0 + I * dx
            ya = field.y0 + J * dx
            # slab test of the ray against each cell square
            lo = np.zeros(xa.shape)
            up = np.full(xa.shape, t_max)
            for oc, vc, c0 in ((ox, vx, xa), (oy, vy, ya)):
                if vc == 0.0:  # (with tol: a ray on a grid line meets both sides,
                    # though c0 + dx of one cell and c0 of the next round apart)
                    up = np.where((oc >= c0 - tol) & (oc <= c0 + dx + tol), up, -np.inf)
                else:
                    ta, tb = (c0 - oc) / vc, (c0 + dx - oc) / vc
                    lo = np.maximum(lo, np.minimum(ta, tb))
                    up = np.minimum(up, np.maximum(ta, tb))
            # F(t) = oz + vz t - patch(u0 + du t, v0 + dv t) = A t^2 + B t + C
            u0 = (ox - xa) / dx
            v0 = (oy - ya) / dx
            du, dv = vx / dx, vy / dx
            g = a00 - a10 - a01 + a11
            e = a10 - a00
            f = a01 - a00
            A = -g * du * dv
            B = vz - (e + g * v0) * du - (f + g * u0) * dv
            C = oz - (a00 + e * u0 + f * v0 + g * u0 * v0)
            disc = B * B - 4 * A * C
            sq = np.sqrt(np.maximum(disc, 0.0))
            lin = np.abs(A) * max(t_max, dx) <= 1e-12 * (np.abs(B) + 1e-300)
            best = np.inf
            for r in (np.where(lin, -C / B, (-B - sq) / (2 * A)),
                      np.where(lin, np.inf, (-B + sq) / (2 * A))):
                for _ in range(2):  # Newton polish
                    fr = A * r * r + B * r + C
                    dfr = 2 * A * r + B
                    r = r - np.where(np.isfinite(r) & (dfr != 0), fr / dfr, 0.0)
                dfr = 2 * A * r + B
                good = ((disc > 0) & (dfr < 0) & np.isfinite(r) & (lo <= up)
                        & (r >= lo - tol) & (r <= up + tol))
                if good.any():
                    best = min(best, float(r[good].min()))
            if np.isfinite(best):
                out[k] = max(best, 0.0)
    return out
