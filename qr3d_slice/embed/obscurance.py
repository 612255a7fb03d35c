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

The surface and the tracers
---------------------------
The occluder is the sampled, bilinearly interpolated surface near the code
(`HeightField`, height_field.py); d is the first *entering* hit on it, found
exactly (no sampling, no step size: trace_numpy.py explains the walk).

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
  and `obscurance`): the walk compiled with numba as one loop per ray, rays
  in parallel over the cores.  A ray stops at its first hit, and a rising
  ray re-does its reach bound as it walks.  5-10x faster than numpy
  (bench/bench_obscurance.py): the embedding calls W several times on ~10^4
  points x 64 rays with an unbounded d_max, and each call must take well
  under 0.15 s.
* `first_hit` (module `trace_numpy`): the same algorithm vectorised in numpy
  over all rays: the second implementation, kept as the numba tracer's
  cross-check and as the description of the walk in array form
  (``tracer=first_hit``).
* `first_hit_bruteforce` (module `trace_numpy`) and `obscurance_bruteforce`
  (here): the references for the tests and the benchmark, every ray against
  every cell, no traversal.
"""

from __future__ import annotations

import numpy as np

from .halton import cosine_hemisphere, orthonormal_frames
from .height_field import HeightField, vector_pair
from .trace_numba import first_hit_numba, obscurance_frames, trace_frames
# the numpy reference: the oracle tracers of ray_distances(tracer=...) and
# obscurance_bruteforce (_trace: first_hit on flat columns, without stacking)
from .trace_numpy import _trace, first_hit, first_hit_bruteforce

__all__ = [
    "rho",
    "ray_distances",
    "obscurance",
    "obscurance_bruteforce",
    # re-exported from their homes (callers import them from here):
    "HeightField",              # height_field
    "first_hit",                # trace_numpy
    "first_hit_bruteforce",     # trace_numpy
    "first_hit_numba",          # trace_numba
]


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


def _check_rays(points, normals):
    p, n = vector_pair(points, normals, "points and normals", "N")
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
