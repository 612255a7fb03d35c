"""Benchmark of `qr3d_slice.embed.obscurance` on a synthetic grooved 33x33 code.

Scene: a 33x33 module pattern (three finder patterns, the rest pseudo-random
from a fixed seed), l_m = 1.2 mm, grooved to a depth D with walls sloped over
0.1 l_m (one sample cell), on a gently curved base surface, sampled at dx =
l_m/10 = 0.12 mm over the code plus a margin (d_max for the short d_max; one
module, as the embedding's height field, for d_max = 1000 mm, which is
"unbounded").  Points: the offset points of the paper's 1:4:4:1 module grid
whose four surrounding cells are black, with normals from the height field;
subsampled/padded to 6000 or 10000 points, 64 rays each.

Prints, per (depth, d_max, points), the three tracers of the same rays in
the same run: the compiled default (`first_hit_numba`: time per `obscurance`
call on a fresh field, best of 3, tables included), the numpy `first_hit`
(best of 2, tables cached; cells walked and solved per ray) and the brute
force on a subset of the points (its time extrapolated to all rays), and
whether numba agrees with numpy on all rays and with the brute force on the
subset to 1e-9.  First the compile / cache-load time of the compiled kernels
in this process.  The machine is shared: the load average is printed.

    /work/venv/bin/python bench/bench_obscurance.py [--quick] [--paper]

--paper adds d_max = 24 and 48 mm, the range in which the paper's Ob_lim =
0.14 can be reached at all.
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np
from scipy.ndimage import distance_transform_edt

from qr3d_slice.embed import trace_numba as tn
from qr3d_slice.embed import trace_numpy as ob  # (ob._STATS: the numpy walk's statistics)
from qr3d_slice.embed.height_field import HeightField
from qr3d_slice.embed.obscurance import obscurance, ray_distances
from qr3d_slice.embed.trace_numpy import first_hit, first_hit_bruteforce

L_M = 1.2
N_MOD = 33


def module_pattern(n=N_MOD, seed=7):
    rng = np.random.default_rng(seed)
    m = rng.random((n, n)) < 0.5
    finder = np.zeros((7, 7), bool)
    finder[[0, 6], :] = finder[:, [0, 6]] = True
    finder[2:5, 2:5] = True
    for (i, j) in ((0, 0), (0, n - 7), (n - 7, 0)):
        # white separator around the finder, then the finder itself
        m[max(i - 1, 0):i + 8, max(j - 1, 0):j + 8] = False
        m[i:i + 7, j:j + 7] = finder
    return m  # m[ix, iy]: module column ix along x, row iy along y


def scene(depth, d_max, dx=L_M / 10, n_points=6000):
    black = module_pattern()
    half = N_MOD * L_M / 2
    margin = (d_max if d_max < 100 else L_M) + dx
    x0 = -half - margin
    nx = int(np.ceil(2 * (half + margin) / dx)) + 1
    xs = x0 + dx * np.arange(nx)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    # black indicator on the sample grid, then a wall sloped over 0.1 l_m
    mi = np.floor((X + half) / L_M).astype(int)
    mj = np.floor((Y + half) / L_M).astype(int)
    inside = (mi >= 0) & (mi < N_MOD) & (mj >= 0) & (mj < N_MOD)
    blk = np.zeros_like(X, bool)
    blk[inside] = black[mi[inside], mj[inside]]
    into = distance_transform_edt(blk) * dx  # distance into black from white
    groove = depth * np.clip(into / (0.1 * L_M), 0.0, 1.0)
    base = 0.004 * X ** 2 - 0.002 * Y ** 2 + 0.3 * np.sin(X / 7.0)
    field = HeightField(x0, x0, dx, base - groove)
    # offset points: nodes of the 1:4:4:1 grid with four black cells around
    frac = np.array([0.0, 0.1, 0.5, 0.9])
    nodes = (np.arange(N_MOD)[:, None] + frac[None, :]).ravel()
    nodes = np.append(nodes, N_MOD)  # in module units
    cells_b = np.repeat(black, 4, axis=0)[:, :]
    cells_b = np.repeat(cells_b, 4, axis=1)  # fine cells (4 per module per axis)
    padded = np.pad(cells_b, 1)
    four = padded[:-1, :-1] & padded[1:, :-1] & padded[:-1, 1:] & padded[1:, 1:]
    pi, pj = np.nonzero(four)
    px = nodes[pi] * L_M - half
    py = nodes[pj] * L_M - half
    rng = np.random.default_rng(3)
    if len(px) >= n_points:
        sel = rng.choice(len(px), n_points, replace=False)
    else:
        sel = np.concatenate([np.arange(len(px)),
                              rng.choice(len(px), n_points - len(px))])
    px, py = px[sel], py[sel]
    # offset points sit on the groove floor (the grid wall samples are sloped)
    pz = field.height(px, py)
    e = 1e-3
    gx = (field.height(px + e, py) - field.height(px - e, py)) / (2 * e)
    gy = (field.height(px, py + e) - field.height(px, py - e)) / (2 * e)
    nrm = np.stack([-gx, -gy, np.ones_like(gx)], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    return field, np.stack([px, py, pz], axis=1), nrm, len(sel)


def best_of(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def same(a, b, tol=1e-9):
    fin = np.isfinite(b)
    return bool((np.isfinite(a) == fin).all() and (not fin.any() or np.abs(a[fin] - b[fin]).max() < tol))


def main(argv):
    quick = "--quick" in argv
    n_rays = 64
    cases = [(depth, d_max, n) for d_max in (3.6, 1000.0) for depth in (1.2, 4.8)
             for n in (6000, 10000)]
    if "--paper" in argv:  # d_max at which Ob_lim = 0.14 is reachable (see the module doc)
        cases += [(4.8, 24.0, 10000), (4.8, 48.0, 10000)]
    if quick:
        cases = [(4.8, 1000.0, 10000)]
    print(f"obscurance benchmark: {N_MOD}x{N_MOD} code, l_m={L_M} mm, dx={L_M / 10:.2f} mm, "
          f"n_rays={n_rays}; numba {numba.__version__}, {numba.get_num_threads()} threads; "
          f"load average {open('/proc/loadavg').read().split()[0]}")
    field, P, Nn, _ = scene(1.2, 3.6, n_points=10)
    t = time.perf_counter()
    obscurance(P, Nn, field, n_rays=n_rays, d_max=3.6)
    t_first = time.perf_counter() - t
    st = tn._trace_kernel.stats
    how = "loaded from the disk cache" if st.cache_hits else "compiled (not in the cache)"
    print(f"first call {t_first:.2f} s: kernels {how} ({numba.threading_layer()} threads)")
    for depth, d_max, n_points in cases:
        field, P, Nn, _ = scene(depth, d_max, n_points=n_points)
        rays = P.shape[0] * n_rays

        def fresh():  # the embedding builds a new field for every call
            return HeightField(field.x0, field.y0, field.dx, field.heights)

        t_nb, W = best_of(lambda: obscurance(P, Nn, fresh(), n_rays=n_rays, d_max=d_max),
                          1 if quick else 3)
        d_nb = ray_distances(P, Nn, field, n_rays=n_rays, d_max=d_max)
        # numpy (tables warmed: built once per field)
        ray_distances(P[:10], Nn[:10], field, n_rays=n_rays, d_max=d_max, tracer=first_hit)
        t_np, d_np = best_of(lambda: ray_distances(P, Nn, field, n_rays=n_rays, d_max=d_max,
                                                   tracer=first_hit), 1 if quick else 2)
        ob._STATS = dict(iters=0, steps=0, cand=0)
        ray_distances(P, Nn, field, n_rays=n_rays, d_max=d_max, tracer=first_hit)
        stats, ob._STATS = ob._STATS, None
        # brute force on a subset of points, the same rays
        n_sub = 4 if (quick or d_max > 100) else 20
        sub = np.random.default_rng(0).choice(P.shape[0], n_sub, replace=False)
        t = time.perf_counter()
        d_bf = ray_distances(P[sub], Nn[sub], field, n_rays=n_rays, d_max=d_max,
                             tracer=first_hit_bruteforce)
        t_bf = (time.perf_counter() - t) * rays / d_bf.size
        print(f"depth {depth:.1f} mm, d_max {d_max:6.1f} mm, grid {field.shape[0]}x{field.shape[1]}, "
              f"{P.shape[0]} pts x {n_rays} rays: hits {np.isfinite(d_nb).mean():.2f}, "
              f"W mean {W.mean():.3f}, W < 0.14: {(W < 0.14).mean():.0%}")
        print(f"    numba {t_nb * 1e3:6.0f} ms = {rays / t_nb / 1e6:5.2f} M rays/s | "
              f"numpy {t_np * 1e3:6.0f} ms ({t_np / t_nb:4.1f}x; cells/ray "
              f"{stats['steps'] / rays:.1f}, solved/ray {stats['cand'] / rays:.1f}) | "
              f"brute force ~{t_bf:6.1f} s ({t_bf / t_nb:.0f}x, {d_bf.size} rays) | "
              f"numba = numpy: {same(d_nb, d_np)}, = brute force: {same(d_nb[sub], d_bf)}")


if __name__ == "__main__":
    main(sys.argv[1:])
