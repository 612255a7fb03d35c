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
from ..parallel import chunks, map_in_order, workers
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
        from ..brep import section_polygons

        zs = np.atleast_1d(np.asarray(zs, dtype=float))
        pieces = self.patch.contours(zs) if self.patch is not None else [None] * len(zs)
        exclude = () if self.patch is None else (self.step.grooved,)
        out = []
        for z, lc in zip(zs, pieces):
            curves = [] if lc is None else [lp.xy if not lp.closed else np.vstack([lp.xy, lp.xy[:1]])
                                            for lp in lc.loops]
            out.append(section_polygons(self.step.brep, float(z) - EPS_H, self.chord_tol,
                                        exclude=exclude, curves=curves))
        return out


def slice_brep(part: Part, profile, z_range: tuple[float, float]) -> list[Layer]:
    """The layers of a STEP part's solid between z_range = (bottom, top), in
    the solid's coordinates (as slicing.slice_solid for surfaces)."""
    lo, hi = (float(z) for z in z_range)
    planes = layer_planes(profile, hi - lo)
    zs = lo + np.asarray(mid_heights(planes))
    slicer = BrepSlicer(part.solid, grooved_patch(part), profile.process.chord_tol_mm)
    runs = [np.asarray(r) for r in chunks(zs, max(1, min(workers(), len(zs) // 16)))]
    regions = [mp for run in map_in_order(_sections, runs, shared=slicer, min_items=2) for mp in run]
    return make_layers(planes, regions, z0=lo)


def _sections(slicer: BrepSlicer, zs: np.ndarray) -> list[MultiPolygon]:
    return slicer.sections(zs)
