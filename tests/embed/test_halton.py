"""Halton sequences and cosine-weighted hemisphere directions (qr3d_slice.embed.halton)."""

import numpy as np
import pytest

from qr3d_slice.embed.halton import (cosine_hemisphere, halton, hemisphere_directions,
                                     orthonormal_frames, radical_inverse)


def test_radical_inverse_known_values():
    assert radical_inverse([0, 1, 2, 3, 4, 5, 6, 7], 2).tolist() == [
        0, 0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875]
    np.testing.assert_array_equal(radical_inverse([1, 2, 3, 4, 5, 9], 3),
                                  [1 / 3, 2 / 3, 1 / 9, 4 / 9, 7 / 9, 1 / 27])
    # correctly rounded for a long index
    i = 123456789
    digits = np.base_repr(i, 3)[::-1]
    exact = sum(int(c) * 3.0 ** -(k + 1) for k, c in enumerate(digits))
    assert radical_inverse([i], 3)[0] == pytest.approx(exact, rel=1e-15)


def test_radical_inverse_rejects_bad_input():
    with pytest.raises(ValueError):
        radical_inverse([1], 1)
    with pytest.raises(ValueError):
        radical_inverse([-1], 2)


def test_halton_points():
    h = halton(6)
    assert h.shape == (6, 2)
    np.testing.assert_array_equal(h[:, 0], [1 / 2, 1 / 4, 3 / 4, 1 / 8, 5 / 8, 3 / 8])
    np.testing.assert_array_equal(h[:, 1], [1 / 3, 2 / 3, 1 / 9, 4 / 9, 7 / 9, 2 / 9])
    np.testing.assert_array_equal(halton(6), h)  # deterministic
    np.testing.assert_array_equal(halton(3, start=3), h[2:5])
    big = halton(4096)
    assert (big > 0).all() and (big < 1).all()
    # low discrepancy: each of the 8 x 9 boxes gets 4096/72 points, +- a few
    counts, _, _ = np.histogram2d(big[:, 0], big[:, 1], bins=(8, 9), range=((0, 1), (0, 1)))
    assert np.abs(counts - 4096 / 72).max() <= 2


def test_cosine_hemisphere_is_cosine_weighted():
    d = cosine_hemisphere(4096)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-15)
    assert (d[:, 2] > 0).all()
    # under the cos(theta)/pi density: E[cos] = 2/3, E[cos^2] = 1/2, E[x] = E[y] = 0
    assert d[:, 2].mean() == pytest.approx(2 / 3, abs=2e-3)
    assert (d[:, 2] ** 2).mean() == pytest.approx(1 / 2, abs=2e-3)
    assert abs(d[:, 0].mean()) < 2e-3 and abs(d[:, 1].mean()) < 2e-3
    # the paper's mapping: phi = 2 pi xi, theta = asin(sqrt(zeta))
    xi, zeta = halton(4096).T
    np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi), 2 * np.pi * xi,
                               atol=1e-12)
    np.testing.assert_allclose(np.arccos(d[:, 2]), np.arcsin(np.sqrt(zeta)), atol=1e-7)


def _normals():
    rng = np.random.default_rng(5)
    n = rng.standard_normal((500, 3))
    special = [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [0, -1, 0],
               [1e-9, 0, -1], [0, 1e-12, -1], [1e-300, 0, 1], [0, 0.6, -0.8]]
    n = np.vstack([n, special])
    return n / np.linalg.norm(n, axis=1)[:, None]


def test_orthonormal_frames_are_orthonormal_and_right_handed():
    n = _normals()
    t, b, nn = orthonormal_frames(n)
    for u in (t, b):
        np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-14)
        np.testing.assert_allclose(np.einsum("ij,ij->i", u, n), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, b), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-14)
    assert np.isfinite(t).all() and np.isfinite(b).all()


def test_hemisphere_directions_about_each_normal():
    n = _normals()
    d = hemisphere_directions(n, 64)
    assert d.shape == (n.shape[0], 64, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=2), 1.0, atol=1e-14)
    local = cosine_hemisphere(64)
    # the local z component is the cosine to the normal, at every point
    np.testing.assert_allclose(np.einsum("ijk,ik->ij", d, n),
                               np.broadcast_to(local[:, 2], (n.shape[0], 64)), atol=1e-14)
    # for n = +z the frame is the identity
    np.testing.assert_allclose(hemisphere_directions([[0.0, 0.0, 1.0]], 64)[0], local,
                               atol=1e-15)
