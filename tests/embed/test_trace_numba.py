"""The compiled tracer (qr3d_slice.embed.trace_numba) against the numpy tracer
and the brute-force reference: the same first entering hits to 1e-9 on random
rays (axis-parallel, vertical, horizontal, grazing, through grid nodes, from
outside the grid and from above everything) over random fields, fields with
NaN holes and grooved code patches; the same Halton rays to the bit; one
compiled signature, cached on disk."""

import os

import numpy as np
import pytest

from qr3d_slice.embed import obscurance as ob
from qr3d_slice.embed import trace_numba as tn
from qr3d_slice.embed.height_field import HeightField
from qr3d_slice.embed.obscurance import obscurance, obscurance_bruteforce, ray_distances, rho
from qr3d_slice.embed.trace_numba import first_hit_numba
from qr3d_slice.embed.trace_numpy import first_hit, first_hit_bruteforce

UP = np.array([[0.0, 0.0, 1.0]])


def random_field(seed, nx=23, ny=17, dx=0.1, holes=0.0):
    rng = np.random.default_rng(seed)
    X, Y = np.meshgrid(np.arange(nx) * dx, np.arange(ny) * dx, indexing="ij")
    h = 0.3 * np.sin(3 * X) * np.cos(2 * Y) + 0.08 * rng.standard_normal((nx, ny))
    h[rng.random(h.shape) < holes] = np.nan
    return HeightField(0.0, 0.0, dx, h)


def grooved_field(depth, seed=5, n_mod=8, lm=1.2, per=10, margin=2):
    """An n_mod x n_mod random module pattern grooved to depth, walls sloped over
    one sample cell, on a curved base; sampled every lm/per with a margin."""
    rng = np.random.default_rng(seed)
    black = rng.random((n_mod, n_mod)) < 0.5
    dx = lm / per
    half = n_mod * lm / 2
    n = n_mod * per + 2 * margin * per + 1
    xs = -half - margin * lm + dx * np.arange(n)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    mi = np.floor((X + half) / lm + 1e-9).astype(int)
    mj = np.floor((Y + half) / lm + 1e-9).astype(int)
    inside = (mi >= 0) & (mi < n_mod) & (mj >= 0) & (mj < n_mod)
    blk = np.zeros(X.shape, bool)
    blk[inside] = black[mi[inside], mj[inside]]
    base = 0.01 * X ** 2 - 0.006 * Y ** 2 + 0.2 * np.sin(X / 3.0)
    return HeightField(xs[0], xs[0], dx, base - depth * blk), black


def random_rays(n, seed, lo=(-0.4, -0.4, -0.5), hi=(2.6, 2.0, 0.7), node=0.1):
    """Random rays with every degenerate kind in its own slice."""
    rng = np.random.default_rng(seed)
    o = rng.uniform(lo, hi, (n, 3))
    d = rng.standard_normal((n, 3))
    s = [int(n * f) for f in (0, 0.08, 0.16, 0.22, 0.3, 0.4, 0.5, 0.58, 0.66, 1.0)]
    d[s[0]:s[1], 0] = 0.0                              # axis-parallel in xy
    d[s[1]:s[2], 1] = 0.0
    d[s[2]:s[3], :2] = 0.0                             # vertical
    d[s[3]:s[4], 2] = 0.0                              # horizontal
    d[s[4]:s[5], 2] = rng.choice([-1, 1], s[5] - s[4]) * 10.0 ** rng.uniform(
        -7, -2, s[5] - s[4])                           # grazing
    d[s[5]:s[6], :2] = np.round(d[s[5]:s[6], :2])       # diagonals through grid nodes
    d[s[5]:s[6], 2] = np.where(np.abs(d[s[5]:s[6], 2]) < 0.1, 0.3, d[s[5]:s[6], 2])
    o[s[5]:s[6], :2] = np.round(o[s[5]:s[6], :2] / node) * node
    o[s[6]:s[7], 0] -= 1.5 * (hi[0] - lo[0])            # from outside the grid
    o[s[7]:s[8], 2] += 2.0                             # from above everything
    d /= np.linalg.norm(d, axis=1)[:, None]
    return o, d


def assert_same_hits(t, ref, atol=1e-9):
    assert t.shape == ref.shape
    assert (np.isfinite(t) == np.isfinite(ref)).all(), np.flatnonzero(
        np.isfinite(t) != np.isfinite(ref))[:10]
    fin = np.isfinite(ref)
    if fin.any():
        np.testing.assert_allclose(t[fin], ref[fin], rtol=0, atol=atol)


# --------------------------------------------------------------------------
# against the brute force and the numpy tracer
# --------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("t_max", [0.35, 3.0, 1000.0])
def test_random_field_equals_bruteforce_and_numpy(seed, t_max):
    f = random_field(seed + 20)
    o, d = random_rays(1500, seed)
    t = first_hit_numba(f, o, d, t_max)
    tb = first_hit_bruteforce(f, o, d, t_max)
    assert_same_hits(t, tb)
    assert_same_hits(t, first_hit(f, o, d, t_max))
    assert np.isfinite(t).sum() > (50 if t_max < 1 else 150)
    assert (t[np.isfinite(t)] <= t_max + 1e-9).all() and (t >= 0).all()


@pytest.mark.parametrize("seed", [3, 4])
def test_nan_holes_equal_bruteforce_and_numpy(seed):
    f = random_field(seed, holes=0.12)
    o, d = random_rays(1500, seed + 7)
    # off the grid lines: a ray running exactly along the edge between a full
    # and an empty cell may be given to either side (see obscurance)
    o[:, :2] += 1e-7
    for t_max in (4.0, 1000.0):
        t = first_hit_numba(f, o, d, t_max)
        assert_same_hits(t, first_hit_bruteforce(f, o, d, t_max))
        assert_same_hits(t, first_hit(f, o, d, t_max))


@pytest.mark.parametrize("depth", [1.2, 4.8])
def test_grooved_patch_rays_equal_bruteforce_and_numpy(depth):
    f, _ = grooved_field(depth)
    (x_lo, x_hi, y_lo, y_hi) = f.extent
    o, d = random_rays(1200, int(depth * 10), lo=(x_lo - 1, y_lo - 1, -depth - 0.5),
                       hi=(x_hi + 1, y_hi + 1, 1.0), node=f.dx)
    for t_max in (3.6, 1000.0):
        t = first_hit_numba(f, o, d, t_max)
        assert_same_hits(t, first_hit_bruteforce(f, o, d, t_max))
        assert_same_hits(t, first_hit(f, o, d, t_max))


@pytest.mark.parametrize("depth", [1.2, 4.8])
def test_grooved_patch_obscurance_equals_bruteforce_and_numpy(depth):
    # the embedding's case: Halton rays from points on the groove floors
    f, black = grooved_field(depth)
    lm, n_mod = 1.2, black.shape[0]
    ii, jj = np.nonzero(black)
    rng = np.random.default_rng(1)
    P = np.c_[(ii + rng.uniform(0.1, 0.9, ii.size)) * lm - n_mod * lm / 2,
              (jj + rng.uniform(0.1, 0.9, jj.size)) * lm - n_mod * lm / 2,
              np.zeros(ii.size)][:16]
    P[:, 2] = f.height(P[:, 0], P[:, 1])
    e = 1e-4
    gx = (f.height(P[:, 0] + e, P[:, 1]) - f.height(P[:, 0] - e, P[:, 1])) / (2 * e)
    gy = (f.height(P[:, 0], P[:, 1] + e) - f.height(P[:, 0], P[:, 1] - e)) / (2 * e)
    N = np.c_[-gx, -gy, np.ones_like(gx)]
    for d_max in (3.6, 1000.0):
        d = ray_distances(P, N, f, d_max=d_max)
        assert_same_hits(d, ray_distances(P, N, f, d_max=d_max, tracer=first_hit))
        d_bf = ray_distances(P, N, f, d_max=d_max, tracer=first_hit_bruteforce)
        assert_same_hits(d, d_bf)
        W = obscurance(P, N, f, d_max=d_max)
        np.testing.assert_allclose(W, rho(d_bf, d_max).mean(axis=1), atol=1e-9)
        assert W.min() < 0.95
    np.testing.assert_allclose(W[:4], obscurance_bruteforce(P[:4], N[:4], f, d_max=d_max),
                               atol=1e-9)


def test_grazing_rays_over_a_plane_and_a_step():
    dx = 0.1
    xs = np.arange(-30, 31) * dx
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    f = HeightField(xs[0], xs[0], dx, np.where(X > 1.0, 0.5, 0.0) + 0.0 * Y)
    rng = np.random.default_rng(9)
    n = 800
    phi = rng.uniform(0, 2 * np.pi, n)
    slope = rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-9, -1, n)
    d = np.c_[np.cos(phi), np.sin(phi), slope]
    d /= np.linalg.norm(d, axis=1)[:, None]
    o = np.c_[rng.uniform(-2.5, 0.5, (n, 2)), 10.0 ** rng.uniform(-9, -3, n)]
    for t_max in (2.0, 1000.0):
        t = first_hit_numba(f, o, d, t_max)
        assert_same_hits(t, first_hit_bruteforce(f, o, d, t_max))
        assert_same_hits(t, first_hit(f, o, d, t_max))
        # descending rays hit the plane at oz / |slope| (or the step's wall first)
        with np.errstate(divide="ignore"):
            t_plane = o[:, 2] / -d[:, 2]
        down = (d[:, 2] < 0) & (t_plane * np.hypot(d[:, 0], d[:, 1]) < 0.5)
        assert down.sum() > 50
        np.testing.assert_allclose(t[down], t_plane[down], rtol=1e-9)


# --------------------------------------------------------------------------
# the default path
# --------------------------------------------------------------------------

def test_default_tracer_builds_the_same_rays_to_the_bit():
    # ray_distances' default builds the Halton rays inside the compiled loop;
    # through the generic (M, 3) path they come from _halton_rays: same bits
    f, black = grooved_field(2.4)
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-4, 4, (40, 2)), np.zeros(40)]
    P[:, 2] = f.height(P[:, 0], P[:, 1])
    N = np.c_[rng.normal(0, 0.3, (40, 2)), np.ones(40)]
    d = ray_distances(P, N, f, d_max=1000.0, n_rays=96)
    generic = ray_distances(P, N, f, d_max=1000.0, n_rays=96,
                            tracer=lambda *a: first_hit_numba(*a))
    np.testing.assert_array_equal(d, generic)
    assert np.isfinite(d).mean() > 0.2


@pytest.mark.parametrize("d_max, holes", [(0.6, 0.0), (3.0, 0.05), (1000.0, 0.0)])
def test_obscurance_applies_rho_per_ray_as_the_mean_of_rho(d_max, holes):
    # obscurance's compiled loop sums rho ray by ray; the reference takes the
    # distances out first and applies obscurance.rho in numpy
    f = grooved_field(2.4)[0]
    if holes:
        f = HeightField(f.x0, f.y0, f.dx, np.where(
            np.random.default_rng(3).random(f.heights.shape) < holes, np.nan, f.heights))
    rng = np.random.default_rng(4)
    P = np.c_[rng.uniform(-4, 4, (300, 2)), np.zeros(300)]
    P[:, 2] = np.nan_to_num(f.height(P[:, 0], P[:, 1]))
    N = np.c_[rng.normal(0, 0.3, (300, 2)), np.ones(300)]
    w = obscurance(P, N, f, d_max=d_max, b=0.2)
    ref = rho(ray_distances(P, N, f, d_max=d_max), d_max, 0.2).mean(axis=1)
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e-12)
    assert w.min() < 0.8 and np.ptp(w) > 0.1          # walls near some points, open sky at others


def test_edge_cases():
    f = random_field(1)
    empty = np.zeros((0, 3))
    assert first_hit_numba(f, empty, empty, 1.0).shape == (0,)
    assert ray_distances(empty, empty, f, d_max=1.0).shape == (0, 64)
    allnan = HeightField(0, 0, 0.1, np.full((5, 6), np.nan))
    o, d = random_rays(50, 3)
    np.testing.assert_array_equal(first_hit_numba(allnan, o, d, 5.0), np.inf)
    # t_max = 0: only a hit at the origin itself counts
    assert np.isinf(first_hit_numba(f, [[1.0, 1.0, 2.0]], [[0.0, 0.0, -1.0]], 0.0)).all()
    with pytest.raises(ValueError):
        first_hit_numba(f, [[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]], -1.0)
    with pytest.raises(ValueError):
        first_hit_numba(f, [[np.nan, 0.0, 0.0]], [[0.0, 0.0, 1.0]], 1.0)
    # tables are built once per field and kept on it
    assert tn.field_tables(f) is tn.field_tables(f)


def test_tables():
    f = random_field(6, holes=0.1)
    coef, ctest, levels = tn.field_tables(f)
    h = f.heights
    cmax = np.fmax(np.fmax(h[:-1, :-1], h[1:, :-1]), np.fmax(h[:-1, 1:], h[1:, 1:]))
    empty = np.isnan(h[:-1, :-1] + h[1:, :-1] + h[:-1, 1:] + h[1:, 1:])
    cmax[empty] = -np.inf
    np.testing.assert_array_equal(levels[0], cmax)
    assert (ctest >= cmax).all() and (ctest[~empty] - cmax[~empty] < 1e-11).all()
    nxc, nyc = cmax.shape
    assert 2 ** (levels.shape[0] - 1) - 1 >= max(nxc, nyc)
    for k in range(levels.shape[0]):
        r = 2 ** k - 1
        for i, j in ((0, 0), (5, 7), (nxc - 1, nyc - 1), (11, 3)):
            win = cmax[max(i - r, 0):i + r + 1, max(j - r, 0):j + r + 1]
            assert levels[k, i, j] == win.max()
    # the bilinear coefficients of the full cells
    np.testing.assert_array_equal(coef[..., 0][~empty], h[:-1, :-1][~empty])


def test_one_signature_cached_on_disk():
    f = random_field(2)
    first_hit_numba(f, [[1.0, 1.0, 1.0]], [[0.0, 0.6, -0.8]], 2)  # an int t_max
    obscurance(np.array([[1.0, 1.0, 1.0]], dtype=np.float32), UP, f, d_max=2)
    first_hit_numba(f, np.ones((3, 3))[:, ::-1], np.ones((3, 3))[::2].repeat(2, 0)[:3], 1.0)
    assert len(tn._trace_kernel.signatures) == 1
    assert len(tn._build_tables.signatures) == 1
    # the cache is on, and its directory writable (numba would otherwise
    # fall back to another directory, or recompile in every process)
    for disp in (tn._trace_kernel, tn._build_tables):
        path = disp._cache._cache_path
        assert os.path.isdir(path) and os.access(path, os.W_OK)
        name = disp.py_func.__name__
        assert any(f.startswith(f"trace_numba.{name}-") for f in os.listdir(path))


def test_numpy_tracer_is_still_available_and_chosen_explicitly(monkeypatch):
    # the numpy tracer is only used when asked for
    f, _ = grooved_field(1.2)
    P = np.array([[0.1, 0.2, 0.0]])
    P[:, 2] = f.height(P[:, 0], P[:, 1])
    calls = []
    monkeypatch.setattr(ob, "_trace", lambda *a: calls.append(1) or np.full(a[1].shape, np.inf))
    ray_distances(P, UP, f, d_max=3.6)
    assert not calls
    ray_distances(P, UP, f, d_max=3.6, tracer=first_hit)
    assert calls
