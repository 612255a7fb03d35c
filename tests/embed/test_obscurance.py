"""Obscurance W(P), eqs. (2)-(4) of the paper (qr3d_slice.embed.obscurance).

References: exact ray/geometry distances in closed form (plane, straight slot
with the grid's own trapezoidal walls, square pit with vertical walls), the
obscurance integral by adaptive quadrature over the cosine-weighted
hemisphere, and the brute-force tracer (every ray against every cell).
"""

import math

import numpy as np
import pytest
from scipy import integrate

from qr3d_slice.embed.halton import hemisphere_directions
from qr3d_slice.embed.height_field import HeightField
from qr3d_slice.embed.obscurance import obscurance, obscurance_bruteforce, ray_distances, rho
from qr3d_slice.embed.trace_numpy import first_hit, first_hit_bruteforce

B = 0.1
UP = np.array([[0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------

def rho_scalar(d, d_max, b=B):
    if not d <= d_max:
        return 1.0
    a = (math.sqrt((1 + b) / b) - 1) / d_max
    return 1 - ((1 + b) / (a * d + 1) ** 2 - b)


def w_quadrature(edge, dist, d_max, phi_breaks):
    """(1/pi) int rho(d) cos(theta) dw = 1/(2 pi) int_phi int_0^1 rho(d(zeta, phi)) dzeta.

    zeta = sin^2 theta.  edge(phi) -> zeta_e: steeper rays (zeta < zeta_e)
    escape over the rim, the others hit at dist(zeta, phi).  The phi range
    phi_breaks[0]..phi_breaks[-1] is scaled to the full circle (symmetry).
    """
    def inner(phi):
        ze = edge(phi)
        if ze >= 1.0:
            return 1.0
        v, _ = integrate.quad(lambda z: rho_scalar(dist(z, phi), d_max), ze, 1.0,
                              epsabs=1e-12, epsrel=1e-11, limit=200)
        return ze + v

    tot = sum(integrate.quad(inner, a, b, epsabs=1e-11, epsrel=1e-10, limit=200)[0]
              for a, b in zip(phi_breaks[:-1], phi_breaks[1:]))
    return tot / (phi_breaks[-1] - phi_breaks[0])


def pit_field(half, depth, dx, margin=3):
    """Square pit [-half, half]^2 of the given depth in the plane z = 0.

    Samples at multiples of dx (half a multiple of dx): the floor is exactly
    the square, the walls rise to 0 within one cell outside it, so the air of
    the grid's surface lies between that of the vertical-walled pits of
    half-widths half and half + dx.
    """
    n = int(round(half / dx)) + margin
    xs = dx * np.arange(-n, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    inside = (np.abs(X) <= half + 1e-9) & (np.abs(Y) <= half + 1e-9)
    return HeightField(xs[0], xs[0], dx, np.where(inside, -depth, 0.0))


def pit_distances(half, depth, z0, dirs):
    """Rays from (0, 0, z0) (z0 in (-depth, 0)) in a vertical-walled square pit."""
    with np.errstate(divide="ignore"):  # t where the ray leaves the square column
        t = half / np.maximum(np.abs(dirs[:, 0]), np.abs(dirs[:, 1]))
    hit = z0 + t * dirs[:, 2] <= 0.0
    return np.where(hit, t, np.inf)


def pit_w_reference(half, depth, d_max):
    """W at the centre of the floor of a vertical-walled square pit (8-fold symmetric)."""
    def r(phi):
        return half / max(abs(math.cos(phi)), abs(math.sin(phi)))

    def edge(phi):
        return r(phi) ** 2 / (r(phi) ** 2 + depth ** 2)

    return w_quadrature(edge, lambda z, phi: r(phi) / math.sqrt(z), d_max, [0.0, math.pi / 4])


class Slot:
    """A straight slot along y, of width w and depth h, sampled at x = (i + 1/2) dx.

    Heights are -h for |x| < w/2 and 0 outside, so with w/2 on a cell's
    middle the bilinear surface is exactly the trapezoid: floor for |x| <=
    xa = w/2 - dx/2, walls rising linearly to 0 at xb = w/2 + dx/2.
    """

    def __init__(self, w=1.2, h=1.2, dx=0.02, d_max=3.6):
        self.h, self.dx, self.d_max = h, dx, d_max
        self.xa, self.xb = w / 2 - dx / 2, w / 2 + dx / 2
        nxh = int(round((w / 2 + 4 * dx) / dx))
        xs = (np.arange(-nxh, nxh) + 0.5) * dx
        ny = int(math.ceil((d_max + 1) / dx))
        ys = dx * np.arange(-ny, ny + 1)
        heights = np.where(np.abs(xs) < w / 2, -h, 0.0)[:, None] * np.ones(ys.size)
        self.field = HeightField(xs[0], ys[0], dx, heights)

    def distance(self, px, z0, ax, az):
        """Exact first hit from (px, y, z0) on the floor along (ax, ., az), az > 0."""
        if ax == 0.0:
            return math.inf
        x = px if ax > 0 else -px  # mirror left-going rays onto the right wall
        k = self.h / self.dx       # wall slope
        den = az - k * abs(ax)
        if den >= 0.0:
            return math.inf
        t = (k * (x - self.xa) - self.h - z0) / den
        xh = x + t * abs(ax)
        return t if t > 0 and self.xa <= xh <= self.xb else math.inf

    def distances(self, px, z0, dirs):
        return np.array([self.distance(px, z0, a, c) for a, _, c in dirs])

    def w_reference(self, px, z0):
        def edge(phi):
            c = math.cos(phi)
            if abs(c) < 1e-300:
                return 1.0
            r = ((self.xb - px) if c > 0 else (self.xb + px)) / abs(c)
            rise = -z0
            return r * r / (r * r + rise * rise)

        def dist(z, phi):
            s = math.sqrt(z)
            return self.distance(px, z0, s * math.cos(phi), math.sqrt(1 - z))

        return w_quadrature(edge, dist, self.d_max, [0.0, math.pi / 2, math.pi])


def random_field(seed=3, nx=23, ny=17, dx=0.1):
    rng = np.random.default_rng(seed)
    X, Y = np.meshgrid(np.arange(nx) * dx, np.arange(ny) * dx, indexing="ij")
    h = 0.3 * np.sin(3 * X) * np.cos(2 * Y) + 0.08 * rng.standard_normal((nx, ny))
    return HeightField(0.0, 0.0, dx, h)


# --------------------------------------------------------------------------
# rho and the height field
# --------------------------------------------------------------------------

def test_rho_endpoints_monotone_and_misses():
    for d_max in (0.5, 3.6, 6.0):
        assert rho(0.0, d_max) == 0.0
        assert rho(d_max, d_max) == pytest.approx(1.0, abs=1e-15)
        d = np.linspace(0, d_max, 1001)
        r = rho(d, d_max)
        assert (np.diff(r) > 0).all()
        np.testing.assert_array_equal(rho([d_max * 1.0001, 1e9, np.inf], d_max), 1.0)
        a = (math.sqrt(11.0) - 1) / d_max
        assert rho(d_max / 3, d_max) == pytest.approx(1 - (1.1 / (a * d_max / 3 + 1) ** 2 - 0.1))
    with pytest.raises(ValueError):
        rho(1.0, 0.0)
    with pytest.raises(ValueError):
        rho(1.0, 1.0, b=0.0)


def test_heightfield_bilinear_and_validation():
    f = random_field()
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 2.2, 200), rng.uniform(0, 1.6, 200)
    i, j = np.floor(x / 0.1).astype(int), np.floor(y / 0.1).astype(int)
    u, v = x / 0.1 - i, y / 0.1 - j
    h = f.heights
    ref = (h[i, j] * (1 - u) * (1 - v) + h[i + 1, j] * u * (1 - v)
           + h[i, j + 1] * (1 - u) * v + h[i + 1, j + 1] * u * v)
    np.testing.assert_allclose(f.height(x, y), ref, atol=1e-14)
    assert np.isnan(f.height([-0.01, 1.0], [0.5, 1.61])).all()
    assert f.extent == pytest.approx((0.0, 2.2, 0.0, 1.6))
    with pytest.raises(ValueError):
        HeightField(0, 0, 0.1, np.zeros((1, 5)))
    with pytest.raises(ValueError):
        HeightField(0, 0, 0.0, np.zeros((3, 3)))
    with pytest.raises(ValueError):
        HeightField(0, 0, 0.1, np.full((3, 3), np.inf))
    # the array is copied and frozen
    a = np.zeros((3, 3))
    g = HeightField(0, 0, 1.0, a)
    a[0, 0] = 5
    assert g.heights[0, 0] == 0 and not g.heights.flags.writeable


# --------------------------------------------------------------------------
# exact values
# --------------------------------------------------------------------------

def test_flat_plane_is_fully_open():
    xs = np.arange(-40, 41) * 0.12
    f = HeightField(xs[0], xs[0], 0.12, np.full((xs.size, xs.size), 0.7))
    rng = np.random.default_rng(1)
    P = np.c_[rng.uniform(-4, 4, (50, 2)), np.full(50, 0.7)]
    W = obscurance(P, np.tile(UP, (50, 1)), f, d_max=3.6)
    np.testing.assert_array_equal(W, 1.0)


@pytest.mark.parametrize("slope", [0.3, -1.0, 2.5])
def test_sloped_plane_with_its_normal_is_open(slope):
    dx = 0.1
    xs = np.arange(-30, 31) * dx
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    f = HeightField(xs[0], xs[0], dx, slope * X + 0.25 * slope * Y)
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-2, 2, (40, 2))]
    P = np.c_[P, slope * P[:, 0] + 0.25 * slope * P[:, 1]]
    n = np.tile([-slope, -0.25 * slope, 1.0], (40, 1))
    np.testing.assert_array_equal(obscurance(P, n, f, d_max=2.0), 1.0)


@pytest.mark.parametrize("alpha_deg", [15.0, 40.0, 70.0])
def test_sloped_ground_with_a_tilted_normal(alpha_deg):
    # normal k on a plane tilted by alpha: the rays below the plane hit it
    # at once (rho ~ 0), the others are open: W = (1 + cos alpha)/2, the
    # cosine-weighted share of the hemisphere above the plane
    alpha = math.radians(alpha_deg)
    s = math.tan(alpha)
    dx = 0.05
    xs = np.arange(-40, 41) * dx
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    f = HeightField(xs[0], xs[0], dx, s * X)
    P = np.array([[0.013, -0.021, s * 0.013]])
    d = ray_distances(P, UP, f, n_rays=4096, d_max=1.5, offset=1e-9)[0]
    dirs = hemisphere_directions(UP, 4096)[0]
    closing = s * dirs[:, 0] - dirs[:, 2]  # rate at which the ray nears the plane
    below = closing > 0
    assert (np.isfinite(d) == below).all()
    # the origin is 1e-9 above the plane (vertically): t = 1e-9 / closing
    np.testing.assert_allclose(d[below], 1e-9 / closing[below], rtol=1e-6)
    W = obscurance(P, UP, f, n_rays=4096, d_max=1.5, offset=1e-9)[0]
    assert W == pytest.approx((1 + math.cos(alpha)) / 2, abs=3e-3)
    # and the same point with the plane's own normal is open
    assert obscurance(P, [[-s, 0.0, 1.0]], f, d_max=1.5)[0] == 1.0


@pytest.mark.parametrize("px", [0.0, 0.3, 0.55])
def test_slot_ray_distances_are_exact(px):
    slot = Slot()
    P = np.array([[px, 0.1, -slot.h]])
    z0 = -slot.h + 1e-6
    dirs = hemisphere_directions(UP, 1024)[0]
    got = ray_distances(P, UP, slot.field, n_rays=1024, d_max=slot.d_max)[0]
    ref = slot.distances(px, z0, dirs)
    ref[ref > slot.d_max] = np.inf
    assert (np.isfinite(got) == np.isfinite(ref)).all()
    fin = np.isfinite(ref)
    assert fin.sum() > 200
    np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-9)


@pytest.mark.parametrize("px", [0.0, 0.55])
def test_slot_halton_estimate_converges_to_the_integral(px):
    slot = Slot()
    P = np.array([[px, 0.0, -slot.h]])
    ref = slot.w_reference(px, -slot.h + 1e-6)
    errs = {n: abs(obscurance(P, UP, slot.field, n_rays=n, d_max=slot.d_max)[0] - ref)
            for n in (64, 1024, 4096)}
    assert errs[64] < 0.01 * ref
    assert errs[1024] < 0.005 * ref
    assert errs[4096] < 0.002 * ref


def test_slot_between_vertical_walls():
    # the trapezoid slot lies between the vertical-walled slots at xa and xb
    # (more air = longer distances = higher W), ray by ray and in W
    slot = Slot()
    px, z0 = 0.2, -slot.h + 1e-6
    dirs = hemisphere_directions(UP, 1024)[0]
    got = ray_distances([[px, 0.0, -slot.h]], UP, slot.field, n_rays=1024,
                        d_max=slot.d_max)[0]

    def vertical(xw):
        ax = np.abs(dirs[:, 0])
        with np.errstate(divide="ignore"):
            t = np.where(dirs[:, 0] > 0, xw - px, xw + px) / ax
        t = np.where(z0 + t * dirs[:, 2] <= 0, t, np.inf)
        return np.where(t <= slot.d_max, t, np.inf)

    lo, hi = vertical(slot.xa), vertical(slot.xb)
    fin = np.isfinite(got)
    assert (lo <= got + 1e-12).all()
    assert (got[np.isfinite(hi)] <= hi[np.isfinite(hi)] + 1e-12).all()
    assert (np.isfinite(lo) | ~fin).all()


def test_square_pit_between_vertical_pits_and_converges():
    half, depth, dx, d_max = 0.6, 1.2, 0.006, 3.6
    f = pit_field(half, depth, dx)
    P = np.array([[0.0, 0.0, -depth]])
    z0 = -depth + 1e-6
    dirs = hemisphere_directions(UP, 4096)[0]
    got = ray_distances(P, UP, f, n_rays=4096, d_max=d_max)[0]
    lo = pit_distances(half, depth, z0, dirs)
    hi = pit_distances(half + dx, depth, z0, dirs)
    lo[lo > d_max] = np.inf
    hi[hi > d_max] = np.inf
    # ray by ray: between the two vertical-walled pits
    assert (lo <= got + 1e-12).all() and (got <= hi + 1e-12).all()
    # the integral: W(half) <= W(grid) <= W(half + dx); Halton within the bracket
    w_lo = pit_w_reference(half, depth - 1e-6, d_max)
    w_hi = pit_w_reference(half + dx, depth - 1e-6, d_max)
    assert 0 < w_hi - w_lo < 0.005
    # the Halton estimate of the vertical pit itself, from the exact distances
    for n, tol in ((64, 0.01), (1024, 0.005), (4096, 0.002)):
        d = pit_distances(half, depth, z0, hemisphere_directions(UP, n)[0])
        assert rho(d, d_max).mean() == pytest.approx(w_lo, rel=tol)
    for n, tol in ((64, 0.01), (1024, 0.005), (4096, 0.002)):
        w = obscurance(P, UP, f, n_rays=n, d_max=d_max)[0]
        assert w_lo * (1 - tol) <= w <= w_hi * (1 + tol)


def test_deeper_pit_is_darker():
    # (with d_max = 48 mm the paper's Ob_lim = 0.14 is reached near 4 module
    # depths of a one-module pit)
    half, dx, d_max = 0.6, 0.03, 48.0
    P = np.array([[0.05, -0.1, 0.0]])
    Ws, Ds = [], []
    for depth in (0.3, 0.6, 1.2, 2.4, 4.8):
        f = pit_field(half, depth, dx)
        q = P - [0, 0, depth]
        Ws.append(obscurance(q, UP, f, d_max=d_max)[0])
        Ds.append(ray_distances(q, UP, f, d_max=d_max)[0])
    assert all(a > b for a, b in zip(Ws, Ws[1:]))
    # ray by ray: the deeper pit's walls stop each ray no later
    for a, b in zip(Ds, Ds[1:]):
        assert (b <= a + 1e-12).all()
    assert Ws[-1] < 0.16 and Ws[0] > 0.5


def test_symmetry():
    f = pit_field(0.6, 1.0, 0.03)
    p = np.array([0.21, -0.13, -1.0])
    n = np.array([0.2, -0.1, 1.0])
    n /= np.linalg.norm(n)
    dirs = hemisphere_directions(n[None], 256)[0]
    base = first_hit(f, np.tile(p + 1e-6 * n, (256, 1)), dirs, 3.0)
    assert np.isfinite(base).sum() > 100
    # the field is symmetric under x -> -x, y -> -y and x <-> y: mirrored rays, same hits
    for M in (np.diag([-1.0, 1, 1]), np.diag([1.0, -1, 1]), np.diag([-1.0, -1, 1]),
              np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]])):
        got = first_hit(f, np.tile(M @ (p + 1e-6 * n), (256, 1)), dirs @ M.T, 3.0)
        assert (np.isfinite(got) == np.isfinite(base)).all()
        fin = np.isfinite(base)
        np.testing.assert_allclose(got[fin], base[fin], atol=1e-12)
    # W at the mirrored points (their own Halton frames): equal up to the QMC error
    pts = np.array([M @ p for M in (np.eye(3), np.diag([-1.0, 1, 1]), np.diag([1.0, -1, 1]))])
    nrm = np.array([M @ n for M in (np.eye(3), np.diag([-1.0, 1, 1]), np.diag([1.0, -1, 1]))])
    W = obscurance(pts, nrm, f, n_rays=1024, d_max=3.0)
    assert np.ptp(W) < 0.01


def test_nan_cells_are_empty():
    dx = 0.05
    xs = np.arange(-40, 41) * dx
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    flat = np.zeros_like(X)
    tower = np.where((np.abs(X - 0.4) < 0.2) & (np.abs(Y) < 0.2), 3.0, 0.0)
    P = np.array([[0.0, 0.0, 0.0]])
    assert obscurance(P, UP, HeightField(xs[0], xs[0], dx, tower), d_max=2.0)[0] < 0.95
    holed = np.where(tower > 0, np.nan, flat)
    assert obscurance(P, UP, HeightField(xs[0], xs[0], dx, holed), d_max=2.0)[0] == 1.0
    # nothing but NaN: nothing to hit
    allnan = HeightField(xs[0], xs[0], dx, np.full_like(X, np.nan))
    assert obscurance(P, UP, allnan, d_max=2.0)[0] == 1.0
    # one NaN corner empties the four cells around it: a ray aimed through
    # them passes, a ray aimed at a neighbouring full cell does not
    wall = np.where(X > 0.5, 2.0, 0.0)
    wall_nan = wall.copy()
    i, j = np.argmin(np.abs(xs - 0.55)), np.argmin(np.abs(xs - 0.0))
    wall_nan[i, j] = np.nan
    g = HeightField(xs[0], xs[0], dx, wall_nan)
    o = np.array([[0.0, 0.0, 0.5], [0.0, 0.3, 0.5]])
    d = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    t = first_hit(g, o, d, 2.0)
    assert math.isinf(t[0]) or t[0] > 0.6  # passes the emptied cells
    assert 0.5 < t[1] < 0.55
    np.testing.assert_array_equal(t, first_hit_bruteforce(g, o, d, 2.0))


def test_rays_starting_under_the_surface_are_not_stopped():
    # a point a hair under a plane (as a sampled surface can be): the rays
    # leave the material and are open; entering hits only
    dx = 0.1
    xs = np.arange(-20, 21) * dx
    f = HeightField(xs[0], xs[0], dx, np.zeros((xs.size, xs.size)))
    assert obscurance([[0.0, 0.0, -1e-4]], UP, f, d_max=1.0)[0] == 1.0
    t = first_hit(f, [[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], [[0.6, 0.0, 0.8], [0.6, 0.0, -0.8]],
                  3.0)
    assert math.isinf(t[0]) and t[1] == pytest.approx(0.625, abs=1e-12)


# --------------------------------------------------------------------------
# the traversal against the brute-force reference
# --------------------------------------------------------------------------

def _random_rays(n, seed):
    rng = np.random.default_rng(seed)
    o = np.c_[rng.uniform(-0.4, 2.6, n), rng.uniform(-0.4, 2.0, n), rng.uniform(-0.5, 0.7, n)]
    d = rng.standard_normal((n, 3))
    d[: n // 10, 0] = 0.0                 # axis-parallel in xy
    d[n // 10: n // 5, 1] = 0.0
    d[n // 5: n // 4, :2] = 0.0           # vertical
    d[n // 4: n // 3, 2] = 0.0            # horizontal
    d[n // 3: n // 2, :2] = np.round(d[n // 3: n // 2, :2])  # diagonals through corners
    d[n // 3: n // 2, 2] = np.where(np.abs(d[n // 3: n // 2, 2]) < 0.1, 0.3,
                                    d[n // 3: n // 2, 2])
    o[n // 3: n // 2, :2] = np.round(o[n // 3: n // 2, :2], 1)  # origins on grid nodes
    d /= np.linalg.norm(d, axis=1)[:, None]
    return o, d


@pytest.mark.parametrize("seed", [0, 1])
def test_dda_equals_bruteforce(seed):
    f = random_field(seed + 10)
    o, d = _random_rays(3000, seed)
    t = first_hit(f, o, d, 3.0)
    tb = first_hit_bruteforce(f, o, d, 3.0)
    assert (np.isfinite(t) == np.isfinite(tb)).all()
    fin = np.isfinite(t)
    assert fin.sum() > 300
    np.testing.assert_allclose(t[fin], tb[fin], rtol=0, atol=1e-9)
    # short reach: the same rays cut at t_max
    t_short = first_hit(f, o, d, 0.35)
    cut = np.where(t <= 0.35, t, np.inf)
    assert (np.isfinite(t_short) == np.isfinite(cut)).all()
    np.testing.assert_allclose(t_short[np.isfinite(cut)], cut[np.isfinite(cut)], atol=1e-12)


def test_dda_chunks_and_stragglers(monkeypatch):
    # small chunks whose last rays are walked again in a joint pass: same hits
    import qr3d_slice.embed.trace_numpy as ob
    f = random_field(12)
    o, d = _random_rays(3000, 2)
    ref = first_hit(f, o, d, 3.0)
    monkeypatch.setattr(ob, "_CHUNK", 400)
    monkeypatch.setattr(ob, "_TAIL", 60)
    got = first_hit(f, o, d, 3.0)
    assert (np.isfinite(got) == np.isfinite(ref)).all()
    fin = np.isfinite(ref)
    np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[fin], first_hit_bruteforce(f, o[fin], d[fin], 3.0),
                               rtol=0, atol=1e-9)


def test_dda_equals_bruteforce_with_holes_and_rays_from_outside():
    f = random_field(7)
    h = f.heights.copy()
    rng = np.random.default_rng(4)
    h[rng.random(h.shape) < 0.1] = np.nan
    g = HeightField(f.x0, f.y0, f.dx, h)
    o, d = _random_rays(2000, 5)
    o[:500, 0] -= 1.5  # start well outside the grid
    # off the grid lines: a ray running exactly along the edge between a full
    # and an empty cell may be given to either side
    o[:, :2] += 1e-7
    t = first_hit(g, o, d, 4.0)
    tb = first_hit_bruteforce(g, o, d, 4.0)
    assert (np.isfinite(t) == np.isfinite(tb)).all()
    fin = np.isfinite(t)
    np.testing.assert_allclose(t[fin], tb[fin], rtol=0, atol=1e-9)


def test_obscurance_equals_bruteforce_on_a_grooved_patch():
    dx = 0.12
    xs = np.arange(-30, 31) * dx
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    rng = np.random.default_rng(8)
    black = rng.random((8, 8)) < 0.5
    mi = np.clip(((X + 3.6) // 1.2).astype(int), 0, 7)
    mj = np.clip(((Y + 3.6) // 1.2).astype(int), 0, 7)
    inside = (np.abs(X) < 3.5) & (np.abs(Y) < 3.5)
    h = 0.02 * X ** 2 - 1.2 * (inside & black[mi, mj])
    f = HeightField(xs[0], xs[0], dx, h)
    sel = np.flatnonzero((inside & black[mi, mj]).ravel())[::7][:40]
    P = np.c_[X.ravel()[sel] + 0.03, Y.ravel()[sel] + 0.02, np.zeros(sel.size)]
    P[:, 2] = f.height(P[:, 0], P[:, 1])
    n = np.c_[-0.04 * P[:, 0], np.zeros(sel.size), np.ones(sel.size)]
    W = obscurance(P, n, f, d_max=3.6)
    Wb = obscurance_bruteforce(P, n, f, d_max=3.6)
    np.testing.assert_allclose(W, Wb, atol=1e-9)
    assert W.min() < 0.9


def test_input_validation():
    f = random_field()
    P = np.array([[1.0, 1.0, 0.5]])
    with pytest.raises(ValueError):
        obscurance(P, UP, f, d_max=0.0)
    with pytest.raises(ValueError):
        obscurance(P, UP, f, d_max=np.inf)
    with pytest.raises(ValueError):
        obscurance(P, UP, f, d_max=1.0, n_rays=0)
    with pytest.raises(ValueError):
        obscurance(P, [[0.0, 0.0, 0.0]], f, d_max=1.0)
    with pytest.raises(ValueError):
        obscurance(P[:, :2], UP[:, :2], f, d_max=1.0)
    with pytest.raises(ValueError):
        obscurance([[np.nan, 0, 0]], UP, f, d_max=1.0)
    with pytest.raises(ValueError):
        first_hit(f, P, UP, -1.0)
    assert obscurance(np.zeros((0, 3)), np.zeros((0, 3)), f, d_max=1.0).shape == (0,)
    # normals need not be unit
    np.testing.assert_array_equal(obscurance(P, 5 * UP, f, d_max=1.0),
                                  obscurance(P, UP, f, d_max=1.0))
