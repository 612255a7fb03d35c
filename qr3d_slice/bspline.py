"""Tensor-product B-spline and NURBS surfaces: the geometric core.

A surface of degree (p, q) over clamped knot vectors U, V with an
nu x nv control net.  Rational surfaces are held in homogeneous form
(w*P, w) so that evaluation, knot insertion and splitting are the plain
polynomial algorithms applied to 4-D points (The NURBS Book, ch. 4-5).

Everything is vectorised over parameter arrays: basis functions for N
points are an (N, p+1) array, never a per-point Python loop.

(Being written; API below is the contract the other stages build on.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class BSplineSurface:
    """r(u, v) = sum_ij N_i,p(u) N_j,q(v) w_ij P_ij / sum_ij N_i,p N_j,q w_ij."""

    degree: tuple[int, int]
    knots_u: np.ndarray          # (nu + p + 1,)
    knots_v: np.ndarray          # (nv + q + 1,)
    control_points: np.ndarray   # (nu, nv, 3)
    weights: np.ndarray | None = None  # (nu, nv) or None for a plain B-spline

    # API (implemented in this module):
    #   .domain -> ((u0, u1), (v0, v1));  .rational -> bool;  .shape -> (nu, nv)
    #   .evaluate(u, v) -> (N, 3)                       scattered, broadcast
    #   .derivatives(u, v, order=1) -> (N, order+1, order+1, 3)   [k, l] = d^k/du^k d^l/dv^l
    #   .grid(us, vs) -> (len(us), len(vs), 3)          tensor grid
    #   .grid_derivatives(us, vs, order=1) -> (len(us), len(vs), order+1, order+1, 3)
    #   .normals(u, v) -> (N, 3) unit r_u x r_v, limit normal at poles
    #   .insert_knots(u=[...], v=[...]) -> BSplineSurface   exact refinement
    #   .split(u=[...], v=[...]) -> list[list[BSplineSurface]]   patches [i][j]
    #   .transformed(matrix4) , .to_dict() / BSplineSurface.from_dict(d)
