"""Step 2: the C_3DQR frame."""

import numpy as np

from qr3d_slice.bspline import BSplineSurface
from qr3d_slice.embed.frame import build_frame
from support.surfaces import example_surface


def plane(normal_tilt_deg=20.0):
    """A bilinear tilted plane, u along X, v along Y."""
    t = np.radians(normal_tilt_deg)
    xs = np.linspace(-30, 30, 4)
    pts = np.array([[[x, y, 10 + np.tan(t) * x] for y in xs] for x in xs])
    knots = [0, 0, 0, 0, 1, 1, 1, 1]
    return BSplineSurface((3, 3), knots, knots, pts)


def test_frame_is_orthonormal_right_handed_and_outward():
    s = example_surface("wave")
    f = build_frame(s, (0.5, 0.5), 40.0)
    r = f.rotation
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.allclose(np.cross(f.i, f.j), f.k)
    assert f.k @ s.normals([0.5], [0.5])[0] > 0.9
    assert f.i @ s.derivatives([0.5], [0.5])[0, 1, 0] > 0  # x follows r_u


def test_tilted_plane_gives_its_normal_and_iso_lines():
    s = plane(20.0)
    f = build_frame(s, (0.5, 0.5), 20.0)
    n = np.array([-np.sin(np.radians(20)), 0, np.cos(np.radians(20))])
    assert np.allclose(f.k, n, atol=1e-12)
    assert np.allclose(f.i, [np.cos(np.radians(20)), 0, np.sin(np.radians(20))], atol=1e-12)
    assert np.allclose(f.j, [0, 1, 0], atol=1e-12)


def test_rotate_deg_turns_counter_clockwise_about_k():
    s = plane(0.0)
    f = build_frame(s, (0.5, 0.5), 20.0, rotate_deg=90.0)
    assert np.allclose(f.i, [0, 1, 0], atol=1e-12) and np.allclose(f.j, [-1, 0, 0], atol=1e-12)


def test_pole_rule_on_the_puck_cap():
    s = example_surface("puck")
    f = build_frame(s, (0.0, 0.0), 25.0)
    assert f.pole
    assert np.allclose(f.k, [0, 0, 1], atol=1e-9)
    assert np.allclose(f.i, [1, 0, 0], atol=1e-9)
