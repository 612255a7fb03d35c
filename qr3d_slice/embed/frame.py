"""Step 2: the 3D QR coordinate system C_3DQR at the code's centre (§4.1).

m x m samples around r(u_o, v_o), spaced by the Taylor step
Delta u = l / (|r_u| (m - 1)), are fitted by a plane (PCA: the normal is the
least principal axis).  The normalised tangents r_u, r_v averaged over the
samples and projected onto the plane give a bisector that is turned by -45
and +45 degrees about k to give x and y: the code's axes follow the
iso-parameter lines as far as a square grid can.

Pole rule (the part format): where a tangent vanishes at or near the
centre (the tangent directions around a pole cancel out when averaged) the
x axis is world X projected onto the plane, world Y when X is within 10
degrees of k, and the samples are taken on the tangent plane and projected
onto the surface, since the Taylor step is undefined there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bspline import BSplineSurface
from ..projection import project_along

M_SAMPLES = 11   # m in the paper's m x m samples


@dataclass(frozen=True)
class QRFrame:
    origin: np.ndarray   # r(u_o, v_o)
    i: np.ndarray
    j: np.ndarray
    k: np.ndarray        # out of the solid; grooves go along -k
    pole: bool = False   # the pole rule chose the x axis

    @property
    def rotation(self) -> np.ndarray:
        """Columns i, j, k: local -> world."""
        return np.column_stack([self.i, self.j, self.k])

    def to_world(self, x, y, z=0.0) -> np.ndarray:
        x, y, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float))
        return self.origin + np.stack([x, y, z], axis=-1) @ self.rotation.T

    def to_local(self, points) -> np.ndarray:
        return (np.asarray(points, float) - self.origin) @ self.rotation

    def matrix(self) -> np.ndarray:
        """4x4 local -> world."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.origin
        return m


def _rotate(v: np.ndarray, k: np.ndarray, deg: float) -> np.ndarray:
    """Rotate v (perpendicular to unit k) about k by deg, right-handed."""
    a = np.radians(deg)
    return np.cos(a) * v + np.sin(a) * np.cross(k, v)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def build_frame(surf: BSplineSurface, uv0, size_mm: float, rotate_deg: float = 0.0,
                m: int = M_SAMPLES) -> QRFrame:
    u0, v0 = float(uv0[0]), float(uv0[1])
    d = surf.derivatives([u0], [v0], order=1)[0]
    origin, ru, rv = d[0, 0], d[1, 0], d[0, 1]
    n0 = surf.normals([u0], [v0])[0]
    tiny = 1e-9 * surf.scale
    pole = min(np.linalg.norm(ru), np.linalg.norm(rv)) <= tiny
    (ua, ub), (va, vb) = surf.domain
    offsets = np.arange(m) - 0.5 * (m - 1)
    if not pole:
        du = size_mm / (np.linalg.norm(ru) * (m - 1))
        dv = size_mm / (np.linalg.norm(rv) * (m - 1))
        us = np.clip(u0 + du * offsets, ua, ub)
        vs = np.clip(v0 + dv * offsets, va, vb)
        g = surf.grid_derivatives(us, vs, order=1).reshape(-1, 2, 2, 3)
        samples, tu, tv = g[:, 0, 0], g[:, 1, 0], g[:, 0, 1]
        ok = (np.linalg.norm(tu, axis=1) > tiny) & (np.linalg.norm(tv, axis=1) > tiny)
        mean_u = _unit(tu[ok]).mean(axis=0) if ok.any() else np.zeros(3)
        mean_v = _unit(tv[ok]).mean(axis=0) if ok.any() else np.zeros(3)
        # Tangent directions that cancel out when averaged: a pole nearby.
        pole = min(np.linalg.norm(mean_u), np.linalg.norm(mean_v)) < 0.5
    if pole:
        a = np.array([1.0, 0, 0]) if abs(n0[0]) < 0.9 else np.array([0, 1.0, 0])
        t1 = _unit(np.cross(n0, a))
        t2 = np.cross(n0, t1)
        s = offsets * size_mm / (m - 1)
        xx, yy = np.meshgrid(s, s, indexing="ij")
        plane = origin + xx.reshape(-1, 1) * t1 + yy.reshape(-1, 1) * t2
        samples = project_along(surf, plane + n0, n0).point

    centred = samples - samples.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    k = vecs[:, 0]                      # least variance: the plane's normal
    if k @ n0 < 0:
        k = -k                          # out of the solid, like r_u x r_v
    if pole:
        x = np.array([1.0, 0.0, 0.0])
        if abs(x @ k) > np.cos(np.radians(10.0)):
            x = np.array([0.0, 1.0, 0.0])
        x = _unit(x - (x @ k) * k)
    else:
        hu = _unit(mean_u - (mean_u @ k) * k)
        hv = _unit(mean_v - (mean_v @ k) * k)
        bis = _unit(hu + hv)
        x = _unit(_rotate(bis, k, -45.0))
    x = _unit(_rotate(x, k, rotate_deg))
    y = np.cross(k, x)
    return QRFrame(origin=origin, i=x, j=y, k=k, pole=bool(pole))
