"""The numpy reference tracer: the first entering hit of rays on a HeightField.

`first_hit(field, origins, dirs, t_max)` is the tracing algorithm written
as array operations over all rays; the compiled default
(`trace_numba.first_hit_numba`) is the same algorithm as one loop per ray,
and this module is its oracle (tests, benchmarks, ``tracer=first_hit`` of
`obscurance.ray_distances`), together with `first_hit_bruteforce`, every
ray against every cell, no traversal.

Only *entering* crossings count: a hit is where the ray passes from above the
interpolated surface to below it (into the material).  A ray that starts a
hair below the interpolant -- the sampled surface deviates from the B-spline
by O(curvature dx^2), so a point on the true surface can lie just under it --
is not stopped at t = 0: it leaves the material and is traced on.  (The
obscurance moves the origin by ``offset`` along the normal as usual.)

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
shared edge (height_field.py), so no ray leaks between cells.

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
"""

from __future__ import annotations

import numpy as np

from .height_field import CELL_PAD, HeightField, check_trace_args

__all__ = ["first_hit", "first_hit_bruteforce"]

_STATS = None     # a dict here collects walk statistics (benchmarks)
_CHUNK = 1 << 14  # rays walked together: their state stays in L2
_COMPACT = 3      # compact the active rays once 1/_COMPACT of them are done
_FLUSH = 2        # solve the collected candidate cells every _FLUSH steps
_TAIL = 256       # a chunk hands its last _TAIL walking rays to a joint pass
_BIG = 1e300      # "never" for a crossing parameter, finite so that 0 * _BIG = 0


# --------------------------------------------------------------------------
# the traversal
# --------------------------------------------------------------------------

def first_hit(field: HeightField, origins, dirs, t_max: float) -> np.ndarray:
    """Ray parameter t of the first entering hit in [0, t_max], inf if none: (M,).

    Rays o + t d, (M, 3) each (d unit for t to be a distance).  Amanatides-Woo
    2-D DDA over the cells with the exact bilinear test per cell; see the
    module docstring.  The numpy implementation; `first_hit_numba` is the
    same compiled (and the default of `ray_distances`).
    """
    o, d = check_trace_args(origins, dirs, t_max)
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
    nyp = nyc + 2 * CELL_PAD  # row stride of the padded cell arrays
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
    cell = (ix.astype(np.intp) + CELL_PAD) * nyp + (iy.astype(np.intp) + CELL_PAD)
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
    u0 = ogx + tin * gdx - (cx - CELL_PAD)  # local coordinates of the entry point
    v0 = ogy + tin * gdy - (c - cx * nyp - CELL_PAD)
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
    o, d = check_trace_args(origins, dirs, t_max)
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
