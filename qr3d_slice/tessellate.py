"""Tessellation of B-spline surfaces to a chord tolerance.

The grid is knot-aligned (every knot is a grid line, so creases at
multiple knots are kept exactly) and adaptive per span: a span of
parameter length h whose curve has second derivative bounded by M deviates
from its chord by at most M h^2 / 8, so it gets ceil(h sqrt(M / 8 (tol/2)))
segments; each direction gets half of tol.  M is estimated from samples across the whole other direction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bspline import BSplineSurface, knot_breaks


@dataclass(frozen=True)
class GridMesh:
    """A tensor-grid tessellation: points[i, j] = r(us[i], vs[j])."""

    us: np.ndarray
    vs: np.ndarray
    points: np.ndarray  # (len(us), len(vs), 3)

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (M, 3), faces (F, 3)) with faces oriented like r_u x r_v."""
        nu, nv = len(self.us), len(self.vs)
        idx = np.arange(nu * nv).reshape(nu, nv)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        return self.points.reshape(-1, 3), faces


def adaptive_params(surf: BSplineSurface, tol: float, direction: int,
                    probe: int = 5, max_per_span: int = 4096) -> np.ndarray:
    """Knot-aligned parameters along one direction meeting chord tolerance tol."""
    p = surf.degree[direction]
    knots = surf.knots_u if direction == 0 else surf.knots_v
    other_knots = surf.knots_v if direction == 0 else surf.knots_u
    br = knot_breaks(knots, p)
    ob = knot_breaks(other_knots, surf.degree[1 - direction])
    # Probe points inside every span of both directions.
    f = (np.arange(probe) + 0.5) / probe
    t = (br[:-1, None] + np.diff(br)[:, None] * f).ravel()
    s = np.concatenate([(ob[:-1, None] + np.diff(ob)[:, None] * f).ravel(), ob])
    if direction == 0:
        d2 = surf.grid_derivatives(t, s, order=2)[:, :, 2, 0]
        m = np.linalg.norm(d2, axis=2).max(axis=1)
    else:
        d2 = surf.grid_derivatives(s, t, order=2)[:, :, 0, 2]
        m = np.linalg.norm(d2, axis=2).max(axis=0)
    # 1.5x margin: the probes may miss the true maximum inside a span.
    m = 1.5 * m.reshape(len(br) - 1, probe).max(axis=1)
    h = np.diff(br)
    # Half the tolerance per direction: on a grid the two errors add up.
    n = np.clip(np.ceil(h * np.sqrt(m / (4.0 * tol))), 1, max_per_span).astype(int)
    pieces = [br[i] + h[i] * np.arange(n[i]) / n[i] for i in range(len(h))]
    return np.append(np.concatenate(pieces), br[-1])


def tessellate(surf: BSplineSurface, tol: float) -> GridMesh:
    """Grid mesh within chord tolerance tol (mm) of the surface."""
    us = adaptive_params(surf, tol, 0)
    vs = adaptive_params(surf, tol, 1)
    return GridMesh(us, vs, surf.grid(us, vs))
