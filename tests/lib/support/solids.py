"""Solids for the slicer and mesher tests: the examples as SolidSpecs, a
grooved slab and the wave split into five patches like an embedded code."""

from __future__ import annotations

import json

import numpy as np

from qr3d_slice.bspline import BSplineSurface
from qr3d_slice.model import SolidSpec

from .parts import EXAMPLES


def example(name: str) -> tuple[dict, dict]:
    d = json.loads((EXAMPLES / f"{name}.json").read_text())
    return {k: BSplineSurface.from_dict(v) for k, v in d["surfaces"].items()}, d["solid"]


def example_spec(name: str):
    surfs, solid = example(name)
    if solid["kind"] == "slab":
        return SolidSpec.slab(surfs[solid["surface"]], solid["base_z"],
                              label=f"surfaces.{solid['surface']}")
    return SolidSpec.closed(surfs)


def module_knots(n_modules: int, lm: float, start: float = 0.0) -> np.ndarray:
    """Knots of a QR-like 1:4:4:1 grid: 0, .1, .5, .9 of every module, and the end."""
    f = np.array([0.0, 0.1, 0.5, 0.9])
    k = (start + lm * (np.arange(n_modules)[:, None] + f)).ravel()
    return np.append(k, start + lm * n_modules)


def pit_pattern(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = rng.random((n, n)) < 0.45
    m[0, :] = m[-1, :] = m[:, 0] = m[:, -1] = False     # a quiet zone of one module
    return m


def push_pits(surf: BSplineSurface, u0: float, v0: float, lm: float, dark: np.ndarray,
              depth: float) -> BSplineSurface:
    """Push down the control points whose Greville abscissae lie inside a dark
    module, or on the border of dark modules only (adjacent dark modules make
    one groove with a flat floor, as the QR embedding does)."""
    p, q = surf.degree
    gu = np.array([surf.knots_u[i + 1:i + p + 1].mean() for i in range(surf.shape[0])])
    gv = np.array([surf.knots_v[j + 1:j + q + 1].mean() for j in range(surf.shape[1])])

    def modules(g, g0):
        f = (g - g0) / lm
        fl = np.floor(f).astype(int)
        fr = f - fl
        inner = (fr > 0.15) & (fr < 0.85)
        near = np.rint(f).astype(int)
        return [[int(a)] if i else [int(b) - 1, int(b)] for a, b, i in zip(fl, near, inner)]

    mu, mv = modules(gu, u0), modules(gv, v0)
    n = dark.shape[0]
    cp = surf.control_points.copy()
    for i, a in enumerate(mu):
        for j, b in enumerate(mv):
            if all(0 <= x < n and 0 <= y < n and dark[x, y] for x in a for y in b):
                cp[i, j, 2] -= depth
    return surf.with_control_points(cp)


def grooved_slab(n_modules: int = 9, lm: float = 1.2, depth: float = 0.6, tilt: float = 0.05,
                 seed: int = 3) -> BSplineSurface:
    """A tilted flat bicubic over [0, L]^2 (parameters = mm) with square pits."""
    L = n_modules * lm
    t = np.linspace(0.0, L, 4)
    X, Y = np.meshgrid(t, t, indexing="ij")
    cp = np.stack([X, Y, 5.0 + tilt * X + 0.5 * tilt * Y], axis=-1)
    kn = np.r_[[0.0] * 4, [L] * 4]
    s = BSplineSurface((3, 3), kn, kn, cp)
    inner = module_knots(n_modules, lm)[1:-1]
    s = s.insert_knots(inner, inner)
    return push_pits(s, 0.0, 0.0, lm, pit_pattern(n_modules, seed), depth)


def wave_five_patches(qr: bool = False, n_modules: int = 11, lm: float = 1.2):
    """The wave split the way the QR embedding leaves it: a middle patch (fine,
    optionally grooved) and 4 around it (two full strips, two short ones)."""
    surfs, _ = example("wave")
    s = surfs["top"]
    # the wave's parameters are [0, 1] over 80 mm: 1 mm = 1/80
    a = 0.35 if n_modules * lm < 40 else 0.15
    b = a + n_modules * lm / 80.0
    strips = s.split(u=[a, b])
    left, mid, right = strips[0][0], strips[1][0], strips[2][0]
    bottom, middle, top = (row for row in mid.split(v=[a, b])[0])
    ks = module_knots(n_modules, lm / 80.0, a)[1:-1]
    middle = middle.insert_knots(ks, ks)
    if qr:
        middle = push_pits(middle, a, a, lm / 80.0, pit_pattern(n_modules, 5), 0.8)
    return [left, bottom, middle, top, right]
