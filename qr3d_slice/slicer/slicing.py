"""The slicing stage: a solid and a profile in, the stack of layer regions out.

The layer planes come from the profile (first layer, then layer height);
each layer's region is the solid's cross-section at the layer's middle,
cut directly from the B-spline surfaces (section.Slicer), not from a mesh.
"""

from __future__ import annotations

import numpy as np

from ..model import SolidSpec
from ..parallel import chunks, map_in_order, workers
from .layer import Layer, make_layers
from .planes import layer_planes, mid_heights
from .section import BATCH_PLANES, Slicer


def slice_solid(spec: SolidSpec, profile, z_range: tuple[float, float]) -> list[Layer]:
    """The layers of the solid between z_range = (bottom, top) (its bounds),
    in the solid's coordinates: layer k spans planes[k] above the bottom."""
    lo, hi = (float(z) for z in z_range)
    planes = layer_planes(profile, hi - lo)
    zs = lo + np.asarray(mid_heights(planes))
    slicer = Slicer(spec, profile.process.chord_tol_mm)
    # the planes in consecutive runs, one process each (a run shares its grid
    # refinements; the Slicer reaches the workers by the fork)
    runs = [np.asarray(r) for r in chunks(zs, max(1, min(workers(), len(zs) // BATCH_PLANES)))]
    regions = [mp for run in map_in_order(_sections, runs, shared=slicer, min_items=2)
               for mp in run]
    return make_layers(planes, regions, z0=lo)


def _sections(slicer: Slicer, zs: np.ndarray):
    return slicer.sections(zs)
