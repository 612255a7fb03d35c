"""Halton low-discrepancy sequences and cosine-weighted hemisphere directions.

The obscurance integral (paper, eq. (2)) is estimated with quasi-random
directions (section 5, Figure 8): phi_i = 2 pi xi_i, theta_i =
asin(sqrt(zeta_i)), where (xi_i, zeta_i) are the points of the 2-D Halton
sequence in bases 2 and 3.  Everything here is deterministic: no RNG, the same
call always yields the same directions, so embeddings are reproducible.

Index convention: the radical inverse of 0 is 0 in every base, which would
give the degenerate direction theta = 0 (exactly along the normal) twice over
in the first sample; the sequence therefore starts at index ``start=1`` by
default (the usual choice), so the first points are (1/2, 1/3), (1/4, 2/3),
(3/4, 1/9), ...  All values lie strictly inside (0, 1), hence every direction
has cos(theta) > 0 (strictly inside the open hemisphere).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "radical_inverse",
    "halton",
    "cosine_hemisphere",
    "orthonormal_frames",
    "hemisphere_directions",
]


def radical_inverse(indices, base: int) -> np.ndarray:
    """Van der Corput radical inverse of non-negative integers in ``base``.

    phi_b(i) = sum_k d_k b^-(k+1) for i = sum_k d_k b^k.  Vectorised over
    ``indices``; exact to the last bit for double precision (digits are
    accumulated as integers, one division at the end).
    """
    if int(base) != base or base < 2:
        raise ValueError(f"base must be an integer >= 2, got {base!r}")
    base = int(base)
    i = np.asarray(indices, dtype=np.int64)
    if i.size and i.min() < 0:
        raise ValueError("indices must be non-negative")
    i = i.copy()
    num = np.zeros(i.shape, dtype=np.int64)  # reversed digits, as an integer
    den = np.ones(i.shape, dtype=np.int64)   # base ** (number of digits)
    while np.any(i > 0):
        live = i > 0
        d = i % base
        num = np.where(live, num * base + d, num)
        den = np.where(live, den * base, den)
        i //= base
    return num / den


def halton(n: int, bases=(2, 3), start: int = 1) -> np.ndarray:
    """The points start, ..., start+n-1 of the Halton sequence: (n, len(bases))."""
    n = int(n)
    if n < 0:
        raise ValueError("n must be >= 0")
    if start < 0:
        raise ValueError("start must be >= 0")
    idx = np.arange(start, start + n, dtype=np.int64)
    return np.stack([radical_inverse(idx, b) for b in bases], axis=-1)


def cosine_hemisphere(n: int, start: int = 1) -> np.ndarray:
    """n unit directions about +z, cosine-weighted, from Halton (2, 3): (n, 3).

    phi = 2 pi xi (base 2), theta = asin(sqrt(zeta)) (base 3): with zeta
    uniform, sin^2 theta is uniform, i.e. the density is cos(theta)/pi per unit
    solid angle -- the weight of eq. (2), so W is the plain mean of eq. (4).
    """
    xi, zeta = halton(n, (2, 3), start).T
    phi = 2.0 * np.pi * xi
    sin_t = np.sqrt(zeta)
    cos_t = np.sqrt(1.0 - zeta)  # = cos(asin(sqrt(zeta))), no cancellation
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=-1)


def orthonormal_frames(normals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-handed orthonormal frames (t, b, n) about unit normals: 3 x (N, 3).

    Branch-free construction of Duff et al., "Building an orthonormal basis,
    revisited" (JCGT 2017): continuous except across n_z = 0 where it flips
    consistently, and free of the 1/(1 + n_z) blow-up of Frisvad's original
    at n = -z.  ``normals`` must already be unit length.  t x b = n.
    """
    n = np.asarray(normals, dtype=float)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    s = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + z)
    c = x * y * a
    t = np.stack([1.0 + s * x * x * a, s * c, -s * x], axis=-1)
    b = np.stack([c, s + y * y * a, -y], axis=-1)
    return t, b, n


def hemisphere_directions(normals, n_rays: int, start: int = 1) -> np.ndarray:
    """The Halton cosine-weighted directions rotated about each normal: (N, n_rays, 3).

    The same local pattern is used at every point (as in the paper); the
    local z axis is mapped to the normal.
    """
    local = cosine_hemisphere(n_rays, start)  # (R, 3)
    t, b, n = orthonormal_frames(normals)     # (N, 3) each
    return (local[None, :, 0:1] * t[:, None, :]
            + local[None, :, 1:2] * b[:, None, :]
            + local[None, :, 2:3] * n[:, None, :])
