"""The embedding on shapes of our own: a tilted plane, a saddle, a
cylinder's side (an exact rational arc), each read back module by module."""

import numpy as np
import pytest

from qr3d_slice.embed.pipeline import embed
from qr3d_slice.partfile import part_from_dict
from support.embedding import module_depths


def slab(surface: dict, *, data="QR3D SHAPE", module_mm=1.0, ob_lim=0.2, max_offsets=6,
         rotate_deg=0.0):
    doc = {
        "format": "qr3d-part/1", "name": "shape", "units": "mm",
        "surfaces": {"top": surface},
        "solid": {"kind": "slab", "surface": "top", "base_z": 0.0},
        "qr": {"data": data, "surface": "top", "at": {"uv": [0.5, 0.5]}, "module_mm": module_mm,
               "ob_lim": ob_lim, "max_offsets": max_offsets, "rotate_deg": rotate_deg},
        "profile": "zortrax-m200-abs",
    }
    return part_from_dict(doc, file="shape.json")


def graph(f, n=8, p=3, half=40.0):
    """A cubic B-spline graph z = f(x, y) over [-half, half]^2 (control
    points at the Greville points: exact for linear f, close otherwise)."""
    inner = [float(t) for t in np.linspace(0, 1, n - p + 1)[1:-1]]
    knots = [0.0] * (p + 1) + inner + [1.0] * (p + 1)
    k = np.array(knots)
    g = np.array([k[i + 1:i + p + 1].mean() for i in range(n)])
    x = -half + 2 * half * g
    xx, yy = np.meshgrid(x, x, indexing="ij")
    pts = np.stack([xx, yy, f(xx, yy)], axis=-1)
    return {"degree": [p, p], "knots_u": knots, "knots_v": knots, "control_points": pts.tolist()}


def cylinder_roof(radius=40.0, centre_z=-25.0, half_y=40.0):
    """Top of a cylinder along y: an exact rational quadratic arc from 135 to
    45 degrees in x-z (u), a cubic that is linear in y (v)."""
    c = np.cos(np.radians(45))
    arc = [(-radius * c, radius * c, 1.0), (0.0, radius / c, c), (radius * c, radius * c, 1.0)]
    ys = np.linspace(-half_y, half_y, 4)
    pts = [[[float(x), float(y), float(centre_z + z)] for y in ys] for x, z, _ in arc]
    # u runs along +x, v along +y: r_u x r_v points up.
    w = [[float(wt)] * 4 for _, _, wt in arc]
    return {"degree": [2, 3], "knots_u": [0, 0, 0, 1, 1, 1], "knots_v": [0, 0, 0, 0, 1, 1, 1, 1],
            "control_points": pts, "weights": w}


SHAPES = {
    "tilted plane": lambda: slab(graph(lambda x, y: 15 + 0.2 * x + 0.1 * y)),
    "saddle": lambda: slab(graph(lambda x, y: 15 + (x * x - y * y) / 300.0)),
    "cylinder side": lambda: slab(cylinder_roof()),
    "turned 30 degrees": lambda: slab(graph(lambda x, y: 15 + 0.1 * x), rotate_deg=30.0),
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_code_reads_back_on(name):
    part = SHAPES[name]()
    emb = embed(part)
    depth = module_depths(emb)
    lm = emb.grid.module_mm
    seen = depth > 0.5 * lm
    assert np.array_equal(seen, emb.grid.matrix), f"{(seen != emb.grid.matrix).sum()} modules misread"
    assert depth[emb.grid.matrix].min() >= 0.99 * lm
    assert np.abs(depth[~emb.grid.matrix]).max() <= 0.005


def test_tilted_plane_grooves_along_its_normal():
    emb = embed(SHAPES["tilted plane"]())
    n = np.array([-0.2, -0.1, 1.0])
    assert np.allclose(emb.frame.k, n / np.linalg.norm(n), atol=1e-6)


def test_cylinder_is_rational_and_warns_past_20_degrees():
    part = slab(cylinder_roof(radius=25.0, centre_z=-10.0), module_mm=1.0)
    assert part.surfaces["top"].rational
    emb = embed(part)
    assert emb.patches[2].rational
    assert any("degrees" in w for w in emb.warnings)   # a 21 mm code on R = 25 turns ~25 deg
