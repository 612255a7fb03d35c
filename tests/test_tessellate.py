"""Tessellation meets its chord tolerance and keeps every knot line."""

import numpy as np
import pytest

from qr3d_slice.tessellate import tessellate
from support.surfaces import example_surface


@pytest.mark.parametrize("name,tol", [("wave", 0.01), ("tablet", 0.005), ("puck", 0.01)])
def test_chord_error_within_tolerance(name, tol):
    surf = example_surface(name)
    mesh = tessellate(surf, tol)
    p, q = surf.degree
    assert set(np.unique(surf.knots_u[p:-p])) <= set(mesh.us)
    assert set(np.unique(surf.knots_v[q:-q])) <= set(mesh.vs)
    # Deviation of the bilinear cell at its centre from the surface there.
    um = 0.5 * (mesh.us[1:] + mesh.us[:-1])
    vm = 0.5 * (mesh.vs[1:] + mesh.vs[:-1])
    true = surf.grid(um, vm)
    g = mesh.points
    approx = 0.25 * (g[1:, 1:] + g[:-1, 1:] + g[1:, :-1] + g[:-1, :-1])
    assert np.linalg.norm(true - approx, axis=2).max() <= tol


def test_triangles_oriented_like_the_normal():
    surf = example_surface("wave")
    verts, faces = tessellate(surf, 0.05).triangles()
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    n = np.cross(b - a, c - a)
    assert np.all(n[:, 2] > 0)  # the wave's r_u x r_v points up
