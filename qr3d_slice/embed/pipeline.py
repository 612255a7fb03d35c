"""Embed a part's QR code: steps 1-5 of the paper, part in, part out.

`embed` hands on the embedded `Part`: the carrying surface replaced by its
five patches (the middle one grooved) and `qr.embedded` (an `EmbeddedCode`)
recording what was done, so no stage embeds the code twice.  Everything else
of the part -- its profile with the command line's --set, its overrides --
is the part's as given.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import __version__
from ..bspline import BSplineSurface
from ..errors import QR3DError
from ..memo import digest
from ..model import CompositeSurface, EmbeddedCode, Part, Slab, StepSolid
from ..projection import closest_point
from ..qrcode import qr_matrix
from .frame import QRFrame, build_frame
from .grid import CodeGrid
from .groove import GrooveResult, groove
from .knots import N_TZ, CodeKnots, KnotsCross, code_knots
from .refine import RefinedSurface, refine

MAX_VIEW_ANGLE_DEG = 20.0   # the paper saw scanning fail beyond about 20 degrees
QUIET_ZONE_MODULES = 4


CODE_PATCH = 2              # left, bottom, middle (the code), top, right


@dataclass
class Embedding:
    """The embedded part and how it came about (for reports and pictures)."""
    part: Part                 # the part with its code grooved in
    grid: CodeGrid
    frame: QRFrame
    knots: CodeKnots
    refined: RefinedSurface
    grooves: GrooveResult
    original: BSplineSurface
    uv0: tuple[float, float]
    seconds: float
    warnings: list[str] = field(default_factory=list)

    @property
    def patches(self) -> list[BSplineSurface]:
        return self.refined.patches(self.grooves.middle)


def code_centre(surf: BSplineSurface, part: Part) -> tuple[float, float]:
    at = part.qr.at
    if at.uv is not None:
        return float(at.uv[0]), float(at.uv[1])
    res = closest_point(surf, [at.point])
    return float(res.uv[0, 0]), float(res.uv[0, 1])


def slab_thickness(base_z: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda pts: pts[:, 2] - base_z


def embed(part: Part, *, progress: Callable[[str], None] | None = None,
          d_max: float | None = None,
          accept: Callable[[Embedding], bool] | None = None, memo=None) -> Embedding:
    """Steps 1-5 on the part's code surface.  accept, if given, judges every
    finished groove (see groove.groove): the offsets go on until it says yes.
    memo (a qr3d_slice.memo.Memo): reuse where an earlier code of the same
    size went on the same surface of the same part -- its frame, knots,
    refinement and wall thickness, which do not depend on the code's data."""
    t0 = time.perf_counter()
    q = part.qr
    if q is None:
        raise QR3DError(None, "qr", "the part has no QR code to embed")
    if q.embedded is not None:
        raise QR3DError(None, "qr.embedded", "the code is embedded already")
    surf = part.surfaces[q.surface]
    if isinstance(surf, CompositeSurface):
        raise QR3DError(None, f"surfaces.{q.surface}", "the code's surface must be a single "
                        "B-spline patch to embed into, not a composite surface")
    lm, _ = q.module_size(part.profile)
    grid = CodeGrid(qr_matrix(q.data, q.ecc, q.version), lm)
    say = progress or (lambda s: None)
    say(f"code {grid.n}x{grid.n}, module {lm:g} mm, {grid.size_mm:.1f} mm square")
    if memo is None or isinstance(part.solid, StepSolid):
        uv0, frame, ck, rs, thickness, warnings = _placement(part, surf, grid, lm, say)
    else:
        key = digest(_part_geometry(part), repr(part.profile), q.surface, q.at.point, q.at.uv, q.rotate_deg,
                     grid.n, lm)
        uv0, frame, ck, rs, thickness, warnings = memo.get_or(
            "placement", key, lambda: _placement(part, surf, grid, lm, say))
    warnings = list(warnings)

    def embedding(gr: GrooveResult) -> Embedding:
        emb = Embedding(part, grid, frame, ck, rs, gr, surf, uv0,
                        time.perf_counter() - t0, warnings)
        emb.part = embedded_part(part, emb)
        return emb

    gr = groove(surf, frame, grid, ck, rs, ob_lim=q.ob_lim, max_offsets=q.max_offsets,
                local_offsets=q.local_offsets, thickness=thickness, d_max=d_max, progress=say,
                accept=None if accept is None else (lambda g: accept(embedding(g))))
    return embedding(gr)


def _reach_mm(grid: CodeGrid) -> float:
    """From the code's centre to a corner of its transient zone."""
    return float(np.sqrt(2.0) * (grid.half_extent + grid.module_mm))


def _across_seam(part: Part, surf: BSplineSurface, uv0, grid: CodeGrid) -> QR3DError | None:
    """Why a STEP face's code does not go on: it crosses the face's seam, where
    the face's parameters wrap (the code would straddle both ends of them)."""
    if not isinstance(part.solid, StepSolid):
        return None
    from ..brep import seam_distance
    centre = surf.evaluate([uv0[0]], [uv0[1]])[0]
    d = seam_distance(part.solid.brep.faces[part.solid.face], centre)
    reach = _reach_mm(grid)
    if d is None or d >= reach:
        return None
    return QR3DError(part.file, "qr.at", f"the code with its buffer and transient zones crosses "
                     f"the seam of {part.qr.surface}, the edge where that closed face meets "
                     f"itself, {d:.1f} mm from the code's centre: qr3d cannot groove across it. "
                     f"Move the code about {reach - d:.1f} mm or more away from the seam (turn "
                     f"it around the face), or move the seam in CAD")


def _at_pole(part: Part, surf: BSplineSurface, uv0, grid: CodeGrid, *,
             near: bool = False) -> QR3DError | None:
    """A STEP face's code over a pole (within the reach of its zones, or `near`
    as the frame found it): a cap's code is re-netted around its pole
    (embed.disc), which replaces the whole cap; a B-rep face is only cut around
    the code."""
    from ..brep import pole_distance
    centre = surf.evaluate([uv0[0]], [uv0[1]])[0]
    d = pole_distance(part.solid.brep.faces[part.solid.face], centre)
    reach = _reach_mm(grid)
    if not near and (d is None or d >= reach):
        return None
    where = "" if d is None else f", {d:.1f} mm from the code's centre"
    return QR3DError(part.file, "qr.at", f"the code is at a pole of {part.qr.surface}, a point "
                     f"where its parameter lines meet (as at the top of a sphere){where}: qr3d "
                     f"grooves a STEP face's code only away from its poles. Move the code so "
                     f"the pole is outside it and its zones, about {reach:.0f} mm or more away")


def _placement(part: Part, surf: BSplineSurface, grid: CodeGrid, lm: float, say):
    """Steps 1-3, which the code's size decides and its data does not: the
    centre, the PCA frame, the knot grid with its zones, the refined surface
    and the wall thickness the grooves must leave."""
    q = part.qr
    uv0 = code_centre(surf, part)
    if isinstance(part.solid, StepSolid) and (e := _at_pole(part, surf, uv0, grid)):
        raise e
    frame = build_frame(surf, uv0, grid.size_mm, q.rotate_deg)
    if frame.pole and isinstance(part.solid, StepSolid):
        raise _at_pole(part, surf, uv0, grid, near=True)
    if frame.pole:
        from .disc import disc_refine
        ck, rs = disc_refine(surf, frame, grid, uv0, name=q.surface)
    else:
        try:
            ck = code_knots(surf, frame, grid, uv0, name=q.surface)
        except KnotsCross as e:
            raise _across_seam(part, surf, uv0, grid) or e
    warnings = []
    if ck.normal_turn_deg > MAX_VIEW_ANGLE_DEG:
        warnings.append(f"the surface's normal turns up to {ck.normal_turn_deg:.1f} degrees from "
                        f"the code's axis across the code; scanning fails beyond about "
                        f"{MAX_VIEW_ANGLE_DEG:g} degrees")
    if ck.quiet_mm < QUIET_ZONE_MODULES * lm:
        warnings.append(f"only {ck.quiet_mm / lm:.1f} modules of surface surround the code "
                        f"(a quiet zone of {QUIET_ZONE_MODULES} is recommended)")
    if isinstance(part.solid, StepSolid):     # before the work: the zones must fit in the face
        from ..brep import check_code_fits
        check_code_fits(part.solid.brep.faces[part.solid.face], part.solid.face, ck.u_span,
                        ck.v_span, file=part.file)
    say(f"knots: {len(ck.u)} x {len(ck.v)} code lines, transient zone of {N_TZ} intervals"
        + (" (re-netted around the pole)" if frame.pole else ""))
    if not frame.pole:
        rs = refine(surf, frame, ck)
    thickness = slab_thickness(part.solid.base_z) if isinstance(part.solid, Slab) else None
    if thickness is None:
        from .thickness import closed_thickness
        thickness = closed_thickness(part, q.surface, frame.k)

    return uv0, frame, ck, rs, thickness, tuple(warnings)


def _part_geometry(part: Part) -> tuple:
    """Everything of a (non-STEP) part the placement reads: its surfaces and solid."""
    geo = []
    for name in sorted(part.surfaces):
        s = part.surfaces[name]
        for sf in (s.patches if isinstance(s, CompositeSurface) else (s,)):
            geo.append((name, sf.degree, sf.knots_u, sf.knots_v, sf.control_points, sf.weights))
    sol = part.solid
    return (tuple(geo), type(sol).__name__, getattr(sol, "base_z", None))


def embedded_part(part: Part, emb: Embedding) -> Part:
    """The part with the carrying surface replaced by its five patches (left,
    bottom, middle = grooved code, top, right) and the embedding's record."""
    gr, f = emb.grooves, emb.frame
    record = EmbeddedCode(
        by=f"qr3d {__version__}",
        version=int((emb.grid.n - 17) // 4),
        modules=emb.grid.n,
        module_mm=emb.grid.module_mm,
        code_patch=CODE_PATCH,
        frame_origin=tuple(f.origin.tolist()), frame_x=tuple(f.i.tolist()),
        frame_y=tuple(f.j.tolist()), frame_k=tuple(f.k.tolist()),
        global_offsets=gr.global_offsets, local_offsets=gr.local_offsets,
        n_lim_percent=round(gr.n_lim_global, 2),
        n_lim_local_percent=None if gr.n_lim_local is None else round(gr.n_lim_local, 2),
        max_depth_mm=float(gr.depth.max()),
        d_max_mm=gr.d_max,
    )
    surfaces = dict(part.surfaces)
    surfaces[part.qr.surface] = CompositeSurface(tuple(emb.patches))
    qr = dataclasses.replace(part.qr, embedded=record, center_uv=emb.uv0, center_patch=CODE_PATCH)
    solid = part.solid
    if isinstance(solid, StepSolid):
        # the grooved patch goes back into the B-rep under the face's trims; it
        # becomes a face of its own, which the code's surface is now named after
        from ..brep import with_grooved_face
        brep, k = with_grooved_face(solid.brep, solid.face, emb.patches, middle=CODE_PATCH)
        solid = dataclasses.replace(solid, brep=brep, face=k, grooved=k)
        surfaces = {f"face:{k}": surfaces.pop(part.qr.surface)}
        qr = dataclasses.replace(qr, surface=f"face:{k}")
    return dataclasses.replace(part, surfaces=surfaces, qr=qr, solid=solid)
