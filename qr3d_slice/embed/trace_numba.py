"""The obscurance tracer compiled with numba: one loop per ray (the default).

`first_hit_numba(field, origins, dirs, t_max)` is `trace_numpy.first_hit`
written as a compiled per-ray loop: the same exact algorithm (see the
docstring of `trace_numpy`), the same results to rounding (the tests hold it
to 1e-9 against the numpy tracer and the brute-force reference).  Each ray:

1. clip its parameter range to [0, t_max] and to the grid box (slab test);
2. clip it further to where it can still be below the highest sample it can
   reach: rounds of a max-pyramid window (Chebyshev radius 2^k - 1 cells)
   centred on the middle of its remaining xy segment; a rising ray is cut
   where it rises above the window's maximum, a descending one starts where
   it comes down to it, a horizontal one above it is dropped (one round for
   a rising ray -- most of them hit within a few cells, and step 4 goes on
   cutting those that do not -- three for the others);
3. walk the cells its xy projection meets in order (Amanatides-Woo 2-D DDA),
   solving a cell's bilinear patch exactly (the entering root of a quadratic
   in t, cancellation-free) only where the ray gets below the cell's highest
   corner; the first cell with an entering root holds the hit, and the walk
   stops there.  The solve rejects first, without sqrt or division, a patch
   the ray is above at both ends of its stay with no minimum of z - h in
   between (a ray skimming a patch whose highest corner is above it);
4. while it walks, a rising ray re-does step 2 for the rest of its segment
   every _REFRESH cells (the window shrinks as the segment does), so a
   grazing ray stops soon after it clears everything still ahead of it.

Steps 2-4 are exact prunings: a skipped cell cannot hold an entering
crossing.  They are the numpy tracer's prunings, done per ray: its lowest-z
bound per cell is here the exact minimum of the ray's z over its stay in the
cell (z is linear in t), and its pyramid is exact float64 maxima.  Empty
cells (a NaN corner) have maximum -inf and are never solved.  (A root within
the 1e-10 tolerance past the end of a cell is found in the next cell
instead, as the same root: the patches agree on the shared edge.)

The per-field tables (bilinear coefficients, cell maxima, the max pyramid)
are built by a compiled function too, once per field (~3 ms for 350 x 350
samples), and kept on the field object.  The Halton rays of eq. (4) are
built inside the loop from the points' frames (`trace_frames`), not stored.
Rays run in parallel over the cores (``prange`` over the points, 64 rays
each); a ray's work does not depend on the others'.

Compilation: see `qr3d_slice.jit` (compiled on first use, cached on disk).
Every call passes the same argument types (contiguous float64 arrays,
float64 scalars), so one signature is compiled, once per installation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ..jit import njit as _njit
from .height_field import check_trace_args

__all__ = ["first_hit_numba", "trace_frames", "obscurance_frames", "field_tables"]

_ROUNDS_RISING = 1  # reach-bound rounds before a rising ray walks (3 for the others)
_REFRESH = 16     # a rising ray re-does its reach bound every _REFRESH cells
_BIG = 1e300      # "never" for a crossing parameter on an axis the ray does not move along
_EPS = 1e-10      # tolerance of a root at the ends of its cell interval (as in first_hit)
_SLACK = 1e-12    # relative slack of the "gets below the cell's highest corner" test



# --------------------------------------------------------------------------
# per-field tables
# --------------------------------------------------------------------------

@_njit(nogil=True)
def _build_tables(h):
    """coef (nxc, nyc, 4) = (h00, e, f, g), ctest (nxc, nyc), levels (K+1, nxc, nyc).

    h(u, v) = h00 + e u + f v + g u v on the unit square of cell (i, j);
    levels[0] = cmax, the cell's highest corner (-inf, and coef 0, when a
    corner is NaN); levels[k, i, j] = the maximum of cmax over the cells
    within Chebyshev radius 2^k - 1 of (i, j), up to the first radius that
    covers the grid; ctest = cmax plus a relative 1e-12, the threshold of
    the "does the ray get below the cell's highest corner" test (slack for
    the rounding of the ray's z: a cell that might be touched is solved).
    """
    nx, ny = h.shape
    nxc, nyc = nx - 1, ny - 1
    coef = np.zeros((nxc, nyc, 4))
    top = 0
    while (1 << top) - 1 < max(nxc, nyc):
        top += 1
    levels = np.empty((top + 1, nxc, nyc))
    ctest = np.empty((nxc, nyc))
    for i in range(nxc):
        for j in range(nyc):
            a00, a10, a01, a11 = h[i, j], h[i + 1, j], h[i, j + 1], h[i + 1, j + 1]
            if np.isnan(a00) or np.isnan(a10) or np.isnan(a01) or np.isnan(a11):
                levels[0, i, j] = -np.inf
                ctest[i, j] = -np.inf
            else:
                cm = max(max(a00, a10), max(a01, a11))
                levels[0, i, j] = cm
                ctest[i, j] = cm + _SLACK * (1.0 + abs(cm))
                coef[i, j, 0] = a00
                coef[i, j, 1] = a10 - a00
                coef[i, j, 2] = a01 - a00
                coef[i, j, 3] = a00 - a10 - a01 + a11
    tmp = np.empty((nxc, nyc))
    for k in range(top):
        src = levels[k]
        dst = levels[k + 1]
        s = 1 << k  # radius r_k + 1: offsets -s, 0, s of radius r_k cover 2 r_k + 1
        for i in range(nxc):
            for j in range(nyc):
                m = src[i, j]
                if i >= s:
                    m = max(m, src[i - s, j])
                if i + s < nxc:
                    m = max(m, src[i + s, j])
                tmp[i, j] = m
        for i in range(nxc):
            for j in range(nyc):
                m = tmp[i, j]
                if j >= s:
                    m = max(m, tmp[i, j - s])
                if j + s < nyc:
                    m = max(m, tmp[i, j + s])
                dst[i, j] = m
    return coef, ctest, levels


def field_tables(field):
    """The compiled tracer's tables of ``field``, built once and kept on it."""
    tables = field.__dict__.get("_numba_tables")
    if tables is None:
        tables = _build_tables(np.ascontiguousarray(field.heights, dtype=np.float64))
        # the field is a frozen dataclass: set it as functools.cached_property does
        field.__dict__["_numba_tables"] = tables
    return tables


# --------------------------------------------------------------------------
# one ray
# --------------------------------------------------------------------------

@_njit(inline="always", nogil=True)
def _reach_bound(levels, nxc, nyc, ogx, ogy, gdx, gdy, ta, tb):
    """Highest cell maximum within reach of the ray's xy segment [ta, tb]."""
    xa = ogx + ta * gdx
    xb = ogx + tb * gdx
    ya = ogy + ta * gdy
    yb = ogy + tb * gdy
    reach = max(abs(xb - xa), abs(yb - ya)) * 0.5 + 2.0
    k = 0  # the first level whose radius 2^k - 1 covers the reach
    kt = levels.shape[0] - 1
    while k < kt and (1 << k) - 1.0 < reach:
        k += 1
    cx = min(max(math.floor((xa + xb) * 0.5), 0.0), nxc - 1.0)
    cy = min(max(math.floor((ya + yb) * 0.5), 0.0), nyc - 1.0)
    return levels[k, int(cx), int(cy)]


@_njit(inline="always", nogil=True)
def _solve_cell(coef, ix, iy, ogx, ogy, oz, gdx, gdy, dz, tin, tout):
    """t of the entering root of cell (ix, iy) on [tin, tout], or inf (as `_solve_cells`)."""
    u0 = ogx + tin * gdx - ix  # local coordinates of the entry point
    v0 = ogy + tin * gdy - iy
    h00 = coef[ix, iy, 0]
    ce = coef[ix, iy, 1]
    cf = coef[ix, iy, 2]
    cg = coef[ix, iy, 3]
    fu = cf + cg * u0  # dh/dv at the entry
    C = (oz + tin * dz) - (h00 + ce * u0 + fu * v0)
    B = dz - (ce + cg * v0) * gdx - fu * gdy
    A = -cg * gdx * gdy
    # cheap exact rejection first (no sqrt, no division): F > 0 at both ends
    # of the interval and no minimum inside it -- the common case of a ray
    # skimming above a patch whose highest corner is above the ray
    L = tout - tin
    if C > 0.0 and (A * L + B) * L + C > 0.0 and not (A > 0.0 and B < 0.0 and -B < 2.0 * A * L):
        return np.inf
    disc = B * B - 4.0 * A * C
    if not disc > 0.0:
        return np.inf
    sq = math.sqrt(disc)
    if math.copysign(1.0, B) < 0.0:
        s = C / (-0.5 * (B - sq))  # the root with F' = -sqrt(disc), cancellation-free
    else:
        s = (-0.5 * (B + sq)) / A
    if s >= -_EPS and s <= (tout - tin) + _EPS:
        return max(tin + s, 0.0)
    return np.inf


@_njit(inline="always", nogil=True)
def _slab(og, gd, inv, n, t0, t1):
    """[t0, t1] clipped to where the ray is within [0, n] on one axis (an
    empty interval if it never is)."""
    if gd == 0.0:
        return (t0, t1) if og >= 0.0 and og <= n else (np.inf, -np.inf)
    ta = -og * inv
    tb = (n - og) * inv
    return max(t0, min(ta, tb)), min(t1, max(ta, tb))


@_njit(inline="always", nogil=True)
def _dda_axis(og, gd, inv, i):
    """Amanatides-Woo on one axis from cell i: (step, t of the next cell
    boundary, t per cell)."""
    if gd > 0.0:
        return 1, (i + 1.0 - og) * inv, inv
    if gd < 0.0:
        return -1, (i - og) * inv, -inv
    return 0, _BIG, _BIG


@_njit(nogil=True)
def _ray(coef, ctest, levels, ogx, ogy, oz, gdx, gdy, dz, t_max):
    """First entering hit of one ray, in grid units in xy (world units in z, t)."""
    nxc, nyc = ctest.shape
    t0 = 0.0
    t1 = t_max
    # clip to the grid box [0, nxc] x [0, nyc]
    invx = 1.0 / gdx  # (inf on an axis the ray does not move along: not used there)
    invy = 1.0 / gdy
    invz = 1.0 / dz
    t0, t1 = _slab(ogx, gdx, invx, nxc, t0, t1)
    t0, t1 = _slab(ogy, gdy, invy, nyc, t0, t1)
    if not t0 <= t1:
        return np.inf
    # clip to where the ray can be below the highest sample it can reach
    # (a rising ray: once, then again as it walks)
    for _ in range(_ROUNDS_RISING if dz > 0.0 else 3):
        bound = _reach_bound(levels, nxc, nyc, ogx, ogy, gdx, gdy, t0, t1)
        if dz > 0.0:
            t1 = min(t1, (bound - oz) * invz)
        elif dz < 0.0:
            t0 = max(t0, (bound - oz) * invz)
        elif oz >= bound:
            return np.inf
        if not t0 <= t1:
            return np.inf

    # Amanatides-Woo initialisation
    ix = int(min(max(math.floor(ogx + t0 * gdx), 0.0), nxc - 1.0))
    iy = int(min(max(math.floor(ogy + t0 * gdy), 0.0), nyc - 1.0))
    sx, tmx, tdx = _dda_axis(ogx, gdx, invx, ix)
    sy, tmy, tdy = _dda_axis(ogy, gdy, invy, iy)
    down = dz < 0.0

    tc = t0
    steps = 0
    while True:
        mx = tmx < tmy
        tx = tmx if mx else tmy  # exit of this cell
        te = min(tx, t_max)
        zlow = oz + dz * (te if down else tc)  # lowest z of the ray in the cell
        if zlow < ctest[ix, iy]:
            t = _solve_cell(coef, ix, iy, ogx, ogy, oz, gdx, gdy, dz, tc, te)
            if t < np.inf:
                return t
        if tx >= t1:
            return np.inf
        tc = tx
        # step to the x neighbour where the x boundary comes first, else y
        ix += sx if mx else 0
        iy += 0 if mx else sy
        tmx += tdx if mx else 0.0
        tmy += 0.0 if mx else tdy
        if ix < 0 or ix >= nxc or iy < 0 or iy >= nyc:
            return np.inf
        steps += 1
        if steps == _REFRESH:
            steps = 0
            if dz > 0.0:
                bound = _reach_bound(levels, nxc, nyc, ogx, ogy, gdx, gdy, tc, t1)
                t1 = min(t1, (bound - oz) * invz)
                if not tc <= t1:
                    return np.inf


@_njit(inline="always", nogil=True)
def _frame_ray(coef, ctest, levels, inv, x0, y0, org, tt, bb, nn, loc, i, j, t_max):
    """First hit of ray j of point i: org[i] + t dir, dir = loc[j] in the
    frame tt, bb, nn [i], computed as `obscurance._halton_rays` does (same
    operations, same order, no FMA: the same directions to the bit)."""
    lx, ly, lz = loc[j, 0], loc[j, 1], loc[j, 2]
    vx = lx * tt[i, 0] + ly * bb[i, 0] + lz * nn[i, 0]
    vy = lx * tt[i, 1] + ly * bb[i, 1] + lz * nn[i, 1]
    vz = lx * tt[i, 2] + ly * bb[i, 2] + lz * nn[i, 2]
    return _ray(coef, ctest, levels, (org[i, 0] - x0) * inv, (org[i, 1] - y0) * inv, org[i, 2],
                vx * inv, vy * inv, vz, t_max)


@_njit(parallel=True)  # = numba.njit(parallel=True, cache=True, fastmath=False, ...)
def _trace_kernel(coef, ctest, levels, x0, y0, dx, org, tt, bb, nn, loc, t_max, out):
    """out[i, j] = first hit of ray j of point i (`_frame_ray`).

    The Halton rays of eq. (4) with loc the local pattern; general rays
    with tt = dirs, bb = nn = 0, loc = [[1, 0, 0]].
    """
    inv = 1.0 / dx
    for i in prange(org.shape[0]):
        for j in range(loc.shape[0]):
            out[i, j] = _frame_ray(coef, ctest, levels, inv, x0, y0, org, tt, bb, nn, loc, i, j, t_max)


@_njit(parallel=True)
def _obscurance_kernel(coef, ctest, levels, x0, y0, dx, org, tt, bb, nn, loc, d_max, b, out):
    """out[i] = W of point i, eq. (4): the mean over its rays of rho(d), eq. (3)
    (`obscurance.rho`, the same operations), without storing the distances."""
    inv = 1.0 / dx
    a = (math.sqrt((1.0 + b) / b) - 1.0) / d_max
    n_rays = loc.shape[0]
    for i in prange(org.shape[0]):
        s = 0.0
        for j in range(n_rays):
            d = _frame_ray(coef, ctest, levels, inv, x0, y0, org, tt, bb, nn, loc, i, j, d_max)
            if d <= d_max:
                s += min(max(1.0 - ((1.0 + b) / (a * d + 1.0) ** 2 - b), 0.0), 1.0)
            else:
                s += 1.0
        out[i] = s / n_rays


# --------------------------------------------------------------------------
# entry points
# --------------------------------------------------------------------------

def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def trace_frames(field, origins, tt, bb, nn, local, t_max: float) -> np.ndarray:
    """First hits of the rays origins[i] + t (local[j] in the frame tt[i], bb[i], nn[i]): (N, R).

    origins, tt, bb, nn: (N, 3); local: (R, 3).  Not checked (callers check).
    """
    org = _f64(origins)
    loc = _f64(local)
    out = np.full((org.shape[0], loc.shape[0]), np.inf)
    coef, ctest, levels = field_tables(field)
    if out.size == 0 or not np.isfinite(ctest).any():
        return out
    _trace_kernel(coef, ctest, levels, float(field.x0), float(field.y0), float(field.dx),
                  org, _f64(tt), _f64(bb), _f64(nn), loc, float(t_max), out)
    return out


def obscurance_frames(field, origins, tt, bb, nn, local, d_max: float, b: float) -> np.ndarray:
    """W of each point from its rays (as `trace_frames`), rho of eq. (3) with
    d_max and b applied per ray inside the loop: (N,).  Not checked."""
    org = _f64(origins)
    loc = _f64(local)
    coef, ctest, levels = field_tables(field)
    if org.shape[0] == 0 or not np.isfinite(ctest).any():
        return np.ones(org.shape[0])      # nothing to hit: every rho is 1
    out = np.empty(org.shape[0])
    _obscurance_kernel(coef, ctest, levels, float(field.x0), float(field.y0), float(field.dx),
                       org, _f64(tt), _f64(bb), _f64(nn), loc, float(d_max), float(b), out)
    return out


def first_hit_numba(field, origins, dirs, t_max: float) -> np.ndarray:
    """Ray parameter t of the first entering hit in [0, t_max], inf if none: (M,).

    `trace_numpy.first_hit` compiled: rays o + t d, (M, 3) each (d unit for t
    to be a distance); same semantics, same results to rounding.
    """
    o, d = check_trace_args(origins, dirs, t_max)
    zero = np.zeros_like(d)
    return trace_frames(field, o, d, zero, zero, np.array([[1.0, 0.0, 0.0]]), float(t_max))[:, 0]
