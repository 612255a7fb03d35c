"""Material left under the grooves of a closed solid.

A groove must leave at least one module of material (the part format).  For
a slab that is the height above base_z; for a closed solid a ray from each
grooved point along -k finds the far wall.  The far wall does not move as
the grooves deepen (only the code's patch changes), so the rays are cast
once, at the first call, and later calls measure against the same walls.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..model import Part, surface_patches
from ..tessellate import tessellate

TESS_TOL = 0.02  # mm: the walls' position matters to well under a module


def closed_thickness(part: Part, carrier: str, k: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    import trimesh

    if part.is_step:            # the walls are the B-rep's other faces
        from ..brep import triangles
        v, f, _ = triangles(part.solid.brep, TESS_TOL)
        verts, faces = [v], [f]
    else:
        verts, faces, base = [], [], 0
        for name, surf in part.surfaces.items():
            for patch in surface_patches(surf):
                v, f = tessellate(patch, TESS_TOL).triangles()
                verts.append(v)
                faces.append(f + base)
                base += len(v)
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    down = -np.asarray(k, float)
    far: dict[str, np.ndarray] = {}

    def left(points: np.ndarray) -> np.ndarray:
        if "wall" not in far or len(far["wall"]) != len(points):
            far["wall"] = _first_hits(mesh, points, down)
        return (points - far["wall"]) @ -down

    return left


def _first_hits(mesh, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The nearest hit along `direction` beyond a hair from each origin
    (origins with no hit get a wall at infinity)."""
    dirs = np.broadcast_to(direction, origins.shape)
    loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    dist = (loc - origins[ray]) @ direction
    keep = dist > 1e-6
    loc, ray, dist = loc[keep], ray[keep], dist[keep]
    order = np.lexsort((dist, ray))
    ray, loc = ray[order], loc[order]
    first = np.r_[True, ray[1:] != ray[:-1]]
    out = origins + 1e9 * direction   # no hit: a wall far away along the ray
    out[ray[first]] = loc[first]
    return out
