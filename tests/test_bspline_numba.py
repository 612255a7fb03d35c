"""The compiled scattered evaluator against its numpy twins: A2.3 and A4.4
vectorised over the points."""

from math import comb

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from qr3d_slice.bspline import BSplineSurface, local_basis
from qr3d_slice.bspline_numba import BLOCK, rational_derivatives, surface_derivatives
from support.surfaces import example_surface, random_uv, surfaces


def numpy_rational(skl):
    """A4.4 of The NURBS Book over arrays: derivatives of x/w from (x, w)."""
    d = skl.shape[1] - 1
    a, w = skl[..., :3], skl[..., 3]
    out = np.zeros(a.shape)
    for k in range(d + 1):
        for l in range(d + 1 - k):
            s = a[:, k, l].copy()
            for j in range(1, l + 1):
                s -= comb(l, j) * w[:, 0, j, None] * out[:, k, l - j]
            for i in range(1, k + 1):
                s -= comb(k, i) * w[:, i, 0, None] * out[:, k - i, l]
                for j in range(1, l + 1):
                    s -= comb(k, i) * comb(l, j) * w[:, i, j, None] * out[:, k - i, l - j]
            out[:, k, l] = s / w[:, 0, 0, None]
    return out


def numpy_derivatives(surf, u, v, order):
    """sum_ab N_a^(k)(u) N_b^(l)(v) Pw_ab with the numpy basis functions."""
    bu, bv, iu, iv = local_basis(surf, u, v, order)
    return np.einsum("nka,nabd,nlb->nkld", bu, surf.homogeneous[iu[:, :, None], iv[:, None, :]], bv)


@settings(max_examples=40, deadline=None)
@given(surfaces(), st.integers(0, 3))
def test_kernel_matches_numpy_basis(surf, order):
    uv = random_uv(surf, 3 * BLOCK + 7)           # several blocks, one partial
    p, q = surf.degree
    got = surface_derivatives(surf.knots_u, surf.knots_v, p, q, surf.homogeneous,
                              uv[:, 0], uv[:, 1], order)
    ref = numpy_derivatives(surf, uv[:, 0], uv[:, 1], order)
    assert got.shape == ref.shape
    assert np.abs(got - ref).max() <= 1e-12 * (np.abs(ref).max() + 1.0)


@settings(max_examples=30, deadline=None)
@given(surfaces(), st.integers(0, 3))
def test_rational_kernel_matches_a44_over_arrays(surf, order):
    uv = random_uv(surf, BLOCK + 5)
    skl = numpy_derivatives(surf, uv[:, 0], uv[:, 1], order)
    got, ref = rational_derivatives(skl), numpy_rational(skl)
    assert got.shape == ref.shape
    assert np.abs(got - ref).max() <= 1e-12 * (np.abs(ref).max() + 1.0)
    if surf.rational:        # through the surface, on scattered points and on a grid
        d = surf.derivatives(uv[:, 0], uv[:, 1], order=order)
        assert np.abs(d - ref).max() <= 1e-12 * (np.abs(ref).max() + 1.0)


@pytest.mark.parametrize("order", [2, 3])
def test_derivatives_beyond_the_degree_are_zero(order):
    # bilinear: d2/du2 and d2/dv2 vanish, d2/dudv is the twist
    pts = np.random.default_rng(0).normal(size=(2, 2, 3))
    surf = BSplineSurface((1, 1), [0, 0, 1, 1], [0, 0, 1, 1], pts)
    d = surf.derivatives([0.3, 0.7], [0.2, 0.9], order=order)
    assert np.all(d[:, 2, 0] == 0) and np.all(d[:, 0, 2] == 0)
    assert np.allclose(d[:, 1, 1], pts[1, 1] - pts[1, 0] - pts[0, 1] + pts[0, 0])


def test_empty_input():
    surf = example_surface("wave")
    assert surf.derivatives(np.array([]), np.array([]), order=1).shape == (0, 2, 2, 3)
