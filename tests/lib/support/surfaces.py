"""Surfaces for the B-spline tests: the examples' surfaces, and random
clamped B-spline / NURBS surfaces (a hypothesis strategy)."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import strategies as st

from qr3d_slice.bspline import BSplineSurface

from .parts import EXAMPLES


def example_surface(name: str, surface: str = "top") -> BSplineSurface:
    doc = json.loads((EXAMPLES / f"{name}.json").read_text())
    return BSplineSurface.from_dict(doc["surfaces"][surface])


def clamped(rng, n, p, lo=0.0, hi=1.0):
    interior = np.sort(rng.uniform(lo, hi, n - p - 1))
    # An occasional repeated knot (up to the degree) tests reduced continuity.
    if n - p - 1 >= 2 and rng.random() < 0.3:
        interior[1] = interior[0]
    return np.concatenate([[lo] * (p + 1), interior, [hi] * (p + 1)])


@st.composite
def surfaces(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    p, q = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    nu, nv = draw(st.integers(p + 1, p + 6)), draw(st.integers(q + 1, q + 6))
    lo, hi = sorted(rng.uniform(-3, 3, 2)) if rng.random() < 0.5 else (0.0, 1.0)
    hi = max(hi, lo + 0.5)
    pts = rng.uniform(-50, 50, (nu, nv, 3))
    w = rng.uniform(0.3, 3.0, (nu, nv)) if draw(st.booleans()) else None
    return BSplineSurface((p, q), clamped(rng, nu, p, lo, hi), clamped(rng, nv, q), pts, w)


def random_uv(surf, n, seed=0):
    rng = np.random.default_rng(seed)
    (u0, u1), (v0, v1) = surf.domain
    uv = np.column_stack([rng.uniform(u0, u1, n), rng.uniform(v0, v1, n)])
    uv[:4] = [[u0, v0], [u1, v1], [u0, v1], [u1, v0]]  # the corners, ends included
    return uv
