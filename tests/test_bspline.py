"""The B-spline core against exact references: scipy's NdBSpline, finite
differences, and the invariance of the surface under refinement/splitting."""

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.interpolate import NdBSpline

from qr3d_slice.bspline import BSplineSurface
from support.surfaces import example_surface, random_uv, surfaces


def reference(surf: BSplineSurface, uv: np.ndarray) -> np.ndarray:
    w = surf.weights if surf.rational else np.ones(surf.shape)
    num = NdBSpline((surf.knots_u, surf.knots_v), surf.control_points * w[..., None], surf.degree)
    den = NdBSpline((surf.knots_u, surf.knots_v), w, surf.degree)
    return num(uv) / den(uv)[:, None]


@settings(max_examples=40, deadline=None)
@given(surfaces())
def test_evaluation_matches_scipy_ndbspline(surf):
    uv = random_uv(surf, 500)
    got = surf.evaluate(uv[:, 0], uv[:, 1])
    ref = reference(surf, uv)
    assert np.abs(got - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


@pytest.mark.parametrize("name", ["wave", "tablet", "puck"])
def test_examples_match_scipy(name):
    surf = example_surface(name)
    uv = random_uv(surf, 5000)
    assert np.abs(surf.evaluate(uv[:, 0], uv[:, 1]) - reference(surf, uv)).max() <= 1e-12 * 100


@settings(max_examples=25, deadline=None)
@given(surfaces())
def test_derivatives_match_finite_differences(surf):
    uv = random_uv(surf, 200, seed=1)[4:]
    (u0, u1), (v0, v1) = surf.domain
    # Stay off knots: a one-sided difference across a knot of reduced
    # continuity would compare two different polynomial pieces.
    h = 1e-6 * (u1 - u0), 1e-6 * (v1 - v0)
    away = (np.min(np.abs(uv[:, :1] - surf.knots_u), axis=1) > 10 * h[0]) & \
           (np.min(np.abs(uv[:, 1:] - surf.knots_v), axis=1) > 10 * h[1])
    uv = uv[away]
    if len(uv) == 0:
        return
    d = surf.derivatives(uv[:, 0], uv[:, 1], order=2)
    du = surf.derivatives(uv[:, 0] + h[0], uv[:, 1], 1) - surf.derivatives(uv[:, 0] - h[0], uv[:, 1], 1)
    dv = surf.derivatives(uv[:, 0], uv[:, 1] + h[1], 1) - surf.derivatives(uv[:, 0], uv[:, 1] - h[1], 1)
    scale1 = np.abs(d[:, :2, :2]).max() + 1.0
    scale2 = np.abs(d).max() + 1.0
    assert np.abs(du[:, 0, 0] / (2 * h[0]) - d[:, 1, 0]).max() <= 1e-5 * scale1
    assert np.abs(dv[:, 0, 0] / (2 * h[1]) - d[:, 0, 1]).max() <= 1e-5 * scale1
    assert np.abs(du[:, 1, 0] / (2 * h[0]) - d[:, 2, 0]).max() <= 1e-4 * scale2
    assert np.abs(du[:, 0, 1] / (2 * h[0]) - d[:, 1, 1]).max() <= 1e-4 * scale2
    assert np.abs(dv[:, 0, 1] / (2 * h[1]) - d[:, 0, 2]).max() <= 1e-4 * scale2


@settings(max_examples=15, deadline=None)
@given(surfaces())
def test_grid_equals_scattered(surf):
    (u0, u1), (v0, v1) = surf.domain
    us, vs = np.linspace(u0, u1, 13), np.linspace(v0, v1, 11)
    g = surf.grid_derivatives(us, vs, order=2)
    uu, vv = np.meshgrid(us, vs, indexing="ij")
    s = surf.derivatives(uu.ravel(), vv.ravel(), order=2).reshape(g.shape)
    assert np.abs(g - s).max() <= 1e-9 * (np.abs(s).max() + 1.0)


def grid_200(surf):
    (u0, u1), (v0, v1) = surf.domain
    return np.linspace(u0, u1, 200), np.linspace(v0, v1, 200)


@settings(max_examples=20, deadline=None)
@given(surfaces(), st.integers(0, 2**32 - 1))
def test_refinement_leaves_surface_unchanged(surf, seed):
    rng = np.random.default_rng(seed)
    (u0, u1), (v0, v1) = surf.domain
    new_u = rng.uniform(u0, u1, rng.integers(1, 40))
    new_v = np.concatenate([rng.uniform(v0, v1, rng.integers(0, 40)), [v0 + 0.5 * (v1 - v0)] * 2])
    ref = surf.insert_knots(new_u, new_v)
    assert ref.shape == (surf.shape[0] + len(new_u), surf.shape[1] + len(new_v))
    assert np.all(np.diff(ref.knots_u) >= 0) and np.all(np.diff(ref.knots_v) >= 0)
    us, vs = grid_200(surf)
    a, b = surf.grid(us, vs), ref.grid(us, vs)
    assert np.abs(a - b).max() <= 1e-9 * np.abs(a).max()


def test_code_grid_refinement_on_wave():
    """The embedding's case: ~160 knots per direction on the wave surface."""
    surf = example_surface("wave")
    new = np.linspace(0.3, 0.7, 160)
    ref = surf.insert_knots(new, new)
    us, vs = grid_200(surf)
    a = surf.grid(us, vs)
    assert np.abs(a - ref.grid(us, vs)).max() <= 1e-9 * np.abs(a).max()


@settings(max_examples=20, deadline=None)
@given(surfaces(), st.integers(0, 2**32 - 1))
def test_split_patches_reproduce_the_surface(surf, seed):
    rng = np.random.default_rng(seed)
    (u0, u1), (v0, v1) = surf.domain
    cu = np.sort(rng.uniform(u0, u1, 2))
    cv = np.concatenate([np.sort(rng.uniform(v0, v1, 2))])
    patches = surf.split(cu, cv)
    bu = [u0, *cu, u1]
    bv = [v0, *cv, v1]
    assert len(patches) == 3 and all(len(r) == 3 for r in patches)
    scale = np.abs(surf.control_points).max()
    for i, row in enumerate(patches):
        for j, patch in enumerate(row):
            (a0, a1), (b0, b1) = patch.domain
            assert (a0, a1, b0, b1) == (bu[i], bu[i + 1], bv[j], bv[j + 1])
            us, vs = np.linspace(a0, a1, 67), np.linspace(b0, b1, 67)
            assert np.abs(patch.grid(us, vs) - surf.grid(us, vs)).max() <= 1e-9 * scale


def test_five_patch_split_of_wave_on_200x200():
    surf = example_surface("wave")
    rows = surf.split([0.31, 0.69], [0.33, 0.71])
    us, vs = grid_200(surf)
    full = surf.grid(us, vs)
    for i, (a0, a1) in enumerate([(0, 0.31), (0.31, 0.69), (0.69, 1)]):
        for j, (b0, b1) in enumerate([(0, 0.33), (0.33, 0.71), (0.71, 1)]):
            iu = (us >= a0) & (us <= a1)
            iv = (vs >= b0) & (vs <= b1)
            got = rows[i][j].grid(us[iu], vs[iv])
            assert np.abs(got - full[np.ix_(iu, iv)]).max() <= 1e-9 * np.abs(full).max()


def test_split_rational_keeps_weights():
    surf = example_surface("tablet")
    assert surf.rational
    patches = surf.split([0.4], [0.6])
    assert all(p.rational for row in patches for p in row)
    uv = random_uv(patches[1][0], 300)
    assert np.abs(patches[1][0].evaluate(*uv.T) - surf.evaluate(*uv.T)).max() <= 1e-12 * 100


def test_normals_unit_and_perpendicular():
    surf = example_surface("wave")
    uv = random_uv(surf, 300)
    n = surf.normals(*uv.T)
    d = surf.derivatives(*uv.T, order=1)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", n, d[:, 1, 0])).max() <= 1e-12 * 100
    assert np.abs(np.einsum("ij,ij->i", n, d[:, 0, 1])).max() <= 1e-12 * 100


def test_limit_normal_at_the_pole_of_a_disc():
    """The puck's top cap collapses its u = 0 edge to the centre (a pole)."""
    surf = example_surface("puck")
    v = np.linspace(0, 1, 9)
    d = surf.derivatives(np.zeros_like(v), v, order=1)
    assert np.abs(np.cross(d[:, 1, 0], d[:, 0, 1])).max() < 1e-9  # r_u x r_v vanishes
    n = surf.normals(np.zeros_like(v), v)
    assert np.allclose(n, [0, 0, 1], atol=1e-6)  # a flat cap: the limit normal is +Z


def test_transformed_is_exact_for_rational():
    surf = example_surface("tablet")
    rot = np.eye(4)
    c, s = np.cos(0.3), np.sin(0.3)
    rot[:2, :2] = [[c, -s], [s, c]]
    rot[:3, 3] = [1, 2, 3]
    uv = random_uv(surf, 100)
    moved = surf.transformed(rot).evaluate(*uv.T)
    expect = surf.evaluate(*uv.T) @ rot[:3, :3].T + rot[:3, 3]
    assert np.abs(moved - expect).max() <= 1e-12 * 100


def test_dict_round_trip():
    surf = example_surface("tablet")
    again = BSplineSurface.from_dict(json.loads(json.dumps(surf.to_dict())))
    assert np.array_equal(again.control_points, surf.control_points)
    assert np.array_equal(again.weights, surf.weights)
