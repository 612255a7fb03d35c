"""The slicing stage: a solid and a profile in, the stack of layer regions out.

The layer planes come from the profile (first layer, then layer height);
each layer's region is the solid's cross-section at the layer's middle,
cut directly from the B-spline surfaces (section.Slicer), not from a mesh.
"""

from __future__ import annotations

import numpy as np

from ..model import SolidSpec
from .layer import Layer, make_layers
from .planes import layer_planes, mid_heights
from .section import Slicer


def slice_solid(spec: SolidSpec, profile, z_range: tuple[float, float] | None = None, *,
                memo=None) -> list[Layer]:
    """The layers of the solid between z_range = (bottom, top), by default
    its own bounds, in the solid's coordinates: layer k spans planes[k]
    above the bottom.

    The bounds come from the slicer's grids (every knot line and the lines
    through the surfaces' critical points: within the grid tolerance of the
    true extremes, closer than a tessellation's vertices) and, for a slab,
    its base.  ``memo``: see section.Slicer (a batch of codes on one part)."""
    slicer = Slicer(spec, profile.process.chord_tol_mm, memo=memo)
    if z_range is None:
        z_range = (spec.base_z if spec.kind == "slab" else slicer.zmin, slicer.zmax)
    lo, hi = (float(z) for z in z_range)
    planes = layer_planes(profile, hi - lo)
    zs = lo + np.asarray(mid_heights(planes))
    # one process: the surface kernels run on every core already (numba's
    # prange), and a fork after their threads started is not safe
    return make_layers(planes, slicer.sections(zs), z0=lo)
