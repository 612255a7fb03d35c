"""Projection onto surfaces: residuals at the 1e-9 mm level, clear failures."""

import numpy as np
import pytest

from qr3d_slice.bspline import BSplineSurface
from qr3d_slice.projection import ProjectionError, closest_point, project_along
from support.surfaces import example_surface


@pytest.mark.parametrize("name", ["wave", "tablet", "puck"])
def test_closest_point_recovers_offset_points(name):
    surf = example_surface(name)
    rng = np.random.default_rng(3)
    uv = rng.uniform(0.05, 0.95, (3000, 2))
    p = surf.evaluate(*uv.T)
    n = surf.normals(*uv.T)
    res = closest_point(surf, p + 0.5 * n)
    assert np.abs(res.distance - 0.5).max() <= 1e-9
    # The residual of the optimality condition: (r - P) is parallel to n.
    d = surf.derivatives(*res.uv.T, order=1)
    e = res.point - (p + 0.5 * n)
    assert np.abs(np.einsum("ij,ij->i", e, d[:, 1, 0])).max() <= 1e-9 * 100
    assert np.abs(np.einsum("ij,ij->i", e, d[:, 0, 1])).max() <= 1e-9 * 100


def test_closest_point_beyond_the_edge_lands_on_the_boundary():
    surf = example_surface("wave")  # spans x, y in [-40, 40]
    res = closest_point(surf, [[60.0, 0.0, 10.0]])
    assert res.uv[0, 0] in (0.0, 1.0) or res.uv[0, 1] in (0.0, 1.0)


@pytest.mark.parametrize("name", ["wave", "tablet"])
def test_projection_along_direction_residual(name):
    surf = example_surface(name)
    rng = np.random.default_rng(4)
    uv = rng.uniform(0.2, 0.8, (4000, 2))
    k = np.array([0.05, -0.03, 1.0])
    k /= np.linalg.norm(k)
    gamma = surf.evaluate(*uv.T) + rng.uniform(-2, 6, (4000, 1)) * k
    res = project_along(surf, gamma, k)
    residual = np.linalg.norm(res.point - (gamma - res.t[:, None] * k), axis=1)
    assert residual.max() <= 1e-9
    assert np.abs(res.uv - uv).max() <= 1e-9


def test_projection_that_misses_the_surface_fails_clearly():
    surf = example_surface("wave")
    gamma = np.array([[0.0, 0.0, 30.0], [100.0, 0.0, 30.0]])
    with pytest.raises(ProjectionError) as err:
        project_along(surf, gamma, [0, 0, 1])
    assert list(err.value.indices) == [1]


def quarter_cylinder(radius=10.0, length=20.0) -> BSplineSurface:
    """x^2 + z^2 = R^2, x, z >= 0, y in [0, L]: a rational quadratic in u."""
    s = np.sqrt(0.5)
    arc = np.array([[radius, 0, 0], [radius, 0, radius], [0, 0, radius]], float)
    pts = np.stack([arc + [0, y, 0] for y in (0.0, length)], axis=1)
    w = np.array([[1, 1], [s, s], [1, 1]], float)
    return BSplineSurface((2, 1), [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], pts, w)


def test_projection_along_onto_a_rational_cylinder_is_exact():
    surf = quarter_cylinder()
    rng = np.random.default_rng(5)
    x, y = rng.uniform(0.0, 9.9, 2000), rng.uniform(0.0, 20.0, 2000)
    gamma = np.column_stack([x, y, np.full_like(x, 30.0)])
    res = project_along(surf, gamma, [0, 0, 1])
    assert np.abs(res.point[:, 2] - np.sqrt(100.0 - x ** 2)).max() <= 1e-9
    assert np.abs(res.t - (30.0 - res.point[:, 2])).max() <= 1e-9


def test_projection_along_reaches_a_pole():
    surf = example_surface("puck")       # a disc: the net's row u = 0 collapses to the centre
    pole = surf.evaluate([0.0], [0.3])[0]
    rng = np.random.default_rng(6)
    xy = np.vstack([[0.0, 0.0], rng.normal(0, 0.05, (50, 2))])
    gamma = pole + np.column_stack([xy, np.full(len(xy), 5.0)])
    res = project_along(surf, gamma, [0, 0, 1])
    residual = np.linalg.norm(res.point - (gamma - res.t[:, None] * [0, 0, 1]), axis=1)
    assert residual.max() <= 1e-9
    assert np.linalg.norm(res.point[0] - pole) <= 1e-9
