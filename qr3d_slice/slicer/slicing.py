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


def slice_solid(spec: SolidSpec, profile, z_range: tuple[float, float]) -> list[Layer]:
    """The layers of the solid between z_range = (bottom, top) (its bounds),
    in the solid's coordinates: layer k spans planes[k] above the bottom."""
    lo, hi = (float(z) for z in z_range)
    planes = layer_planes(profile, hi - lo)
    zs = lo + np.asarray(mid_heights(planes))
    # one process: the surface kernels run on every core already (numba's
    # prange), and a fork after their threads started is not safe
    regions = Slicer(spec, profile.process.chord_tol_mm).sections(zs)
    return make_layers(planes, regions, z0=lo)
