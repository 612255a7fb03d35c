"""The slicing stage for a STEP part: its exact B-rep cut by the layer planes.

Open CASCADE cuts every face of the solid but the grooved one
(brep.section_rings), which is qr3d's own direct slicer's (section.Slicer
with open_edges: the contours z(u, v) = h on the grooved patch, ending on its
boundary): OCCT's surface/plane intersector takes seconds a plane on the
grooved patch and misses pieces (docs/step.md).  The two meet where the
grooved face meets the rest of its old face, along the patch's boundary,
which the grooves do not move; the pieces are joined there end to end.
Both cut the same plane, z - EPS_H, with chords within the profile's
chord_tol_mm of the exact curves.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import MultiPolygon

from ..bspline import BSplineSurface
from ..model import CompositeSurface, Part, SolidSpec, StepSolid
from ..parallel import map_in_order
from .layer import Layer, make_layers
from .planes import layer_planes, mid_heights
from .section import EPS_H, Slicer


def grooved_patch(part: Part) -> BSplineSurface | None:
    """The B-spline of a STEP part's grooved face (None before embedding)."""
    if part.qr is None or part.qr.embedded is None or part.solid.grooved is None:
        return None
    surf = part.surfaces[part.qr.surface]
    if isinstance(surf, CompositeSurface):
        cp = part.qr.embedded.code_patch
        return surf.patches[2 if cp is None else cp]
    return surf


class BrepSlicer:
    """Slices one STEP solid; reuse it for many planes."""

    def __init__(self, step: StepSolid, grooved: BSplineSurface | None, chord_tol: float):
        self.step = step
        self.chord_tol = float(chord_tol)
        self.patch = None
        if grooved is not None:
            spec = SolidSpec.closed([grooved], labels=[f"face:{step.grooved}"], file=step.file)
            self.patch = Slicer(spec, self.chord_tol, open_edges=True)

    def sections(self, zs) -> list[MultiPolygon]:
        """The regions at zs: the grooved patch's pieces here (its surface
        kernels use every core already), Open CASCADE's cuts of the other
        faces over a pool of processes, a layer each."""
        zs = np.atleast_1d(np.asarray(zs, dtype=float))
        pieces = self.patch.contours(zs) if self.patch is not None else [None] * len(zs)
        cuts = [(float(z) - EPS_H, [] if lc is None else
                 [lp.xy if not lp.closed else np.vstack([lp.xy, lp.xy[:1]]) for lp in lc.loops])
                for z, lc in zip(zs, pieces)]
        return map_in_order(_cut, cuts, shared=self)


def _cut(slicer: BrepSlicer, cut) -> MultiPolygon:
    from ..brep import section_polygons
    h, curves = cut
    exclude = () if slicer.patch is None else (slicer.step.grooved,)
    return section_polygons(slicer.step.brep, h, slicer.chord_tol, exclude=exclude, curves=curves)


def slice_brep(part: Part, profile, z_range: tuple[float, float]) -> list[Layer]:
    """The layers of a STEP part's solid between z_range = (bottom, top), in
    the solid's coordinates (as slicing.slice_solid for surfaces)."""
    lo, hi = (float(z) for z in z_range)
    planes = layer_planes(profile, hi - lo)
    zs = lo + np.asarray(mid_heights(planes))
    regions = BrepSlicer(part.solid, grooved_patch(part), profile.process.chord_tol_mm).sections(zs)
    return make_layers(planes, regions, z0=lo)
