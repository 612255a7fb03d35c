"""Embed a part's QR code: steps 1-5 of the paper, part in, part out.

The result is a valid qr3d-part/1 document in which the carrying surface
is replaced by its five patches (the middle one grooved) and `qr.embedded`
records what was done, so no command embeds the code twice.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import __version__
from ..bspline import BSplineSurface
from ..errors import QR3DError
from ..part import CompositeSurface, Part, Slab
from ..projection import closest_point
from ..qrcode import qr_matrix
from .frame import QRFrame, build_frame
from .grid import CodeGrid
from .groove import GrooveResult, groove
from .knots import N_TZ, CodeKnots, code_knots
from .refine import RefinedSurface, refine

MAX_VIEW_ANGLE_DEG = 20.0   # the paper saw scanning fail beyond about 20 degrees
QUIET_ZONE_MODULES = 4


@dataclass
class Embedding:
    document: dict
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


def module_size(part: Part) -> tuple[float, str]:
    """l_m and how it was chosen: qr.module_mm, else alpha x P_r (the paper)."""
    q = part.qr
    if q.module_mm is not None:
        return float(q.module_mm), "qr.module_mm"
    pr = part.profile.printer.resolution_mm
    return q.alpha * pr, f"alpha {q.alpha:g} x P_r {pr:g} mm ({part.profile.name})"


def code_centre(surf: BSplineSurface, part: Part) -> tuple[float, float]:
    at = part.qr.at
    if at.uv is not None:
        return float(at.uv[0]), float(at.uv[1])
    res = closest_point(surf, [at.point])
    return float(res.uv[0, 0]), float(res.uv[0, 1])


def slab_thickness(base_z: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda pts: pts[:, 2] - base_z


def embed(part: Part, *, progress: Callable[[str], None] | None = None,
          d_max: float | None = None) -> Embedding:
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
    lm, _ = module_size(part)
    grid = CodeGrid(qr_matrix(q.data, q.ecc, q.version), lm)
    say = progress or (lambda s: None)
    say(f"code {grid.n}x{grid.n}, module {lm:g} mm, {grid.size_mm:.1f} mm square")
    uv0 = code_centre(surf, part)
    frame = build_frame(surf, uv0, grid.size_mm, q.rotate_deg)
    if frame.pole:
        from .disc import disc_refine
        ck, rs = disc_refine(surf, frame, grid, uv0, name=q.surface)
    else:
        ck = code_knots(surf, frame, grid, uv0, name=q.surface)
    warnings = []
    if ck.normal_turn_deg > MAX_VIEW_ANGLE_DEG:
        warnings.append(f"the surface's normal turns up to {ck.normal_turn_deg:.1f} degrees from "
                        f"the code's axis across the code; scanning fails beyond about "
                        f"{MAX_VIEW_ANGLE_DEG:g} degrees")
    if ck.quiet_mm < QUIET_ZONE_MODULES * lm:
        warnings.append(f"only {ck.quiet_mm / lm:.1f} modules of surface surround the code "
                        f"(a quiet zone of {QUIET_ZONE_MODULES} is recommended)")
    say(f"knots: {len(ck.u)} x {len(ck.v)} code lines, transient zone of {N_TZ} intervals"
        + (" (re-netted around the pole)" if frame.pole else ""))
    if not frame.pole:
        rs = refine(surf, frame, ck)
    thickness = slab_thickness(part.solid.base_z) if isinstance(part.solid, Slab) else None
    if thickness is None:
        from .thickness import closed_thickness
        thickness = closed_thickness(part, q.surface, frame.k)
    gr = groove(surf, frame, grid, ck, rs, ob_lim=q.ob_lim, max_offsets=q.max_offsets,
                local_offsets=q.local_offsets, thickness=thickness, d_max=d_max, progress=say)
    seconds = time.perf_counter() - t0
    emb = Embedding({}, grid, frame, ck, rs, gr, surf, uv0, seconds, warnings)
    emb.document = embedded_document(part, emb)
    return emb


def embedded_document(part: Part, emb: Embedding) -> dict:
    """The part as written by `qr3d embed`: the carrying surface replaced by
    its five patches (left, bottom, middle = grooved code, top, right)."""
    from ..part import part_to_dict, surface_to_dict

    doc = copy.deepcopy(part_to_dict(part))
    name = part.qr.surface
    doc["surfaces"][name] = surface_to_dict(CompositeSurface(tuple(emb.patches)))
    gr, f = emb.grooves, emb.frame
    doc["qr"]["embedded"] = {
        "by": f"qr3d {__version__}",
        "version": int((emb.grid.n - 17) // 4),
        "modules": emb.grid.n,
        "module_mm": emb.grid.module_mm,
        "code_patch": 2,
        "frame_origin": f.origin.tolist(), "frame_x": f.i.tolist(),
        "frame_y": f.j.tolist(), "frame_k": f.k.tolist(),
        "global_offsets": gr.global_offsets, "local_offsets": gr.local_offsets,
        "n_lim_percent": round(gr.n_lim_global, 2),
        "n_lim_local_percent": None if gr.n_lim_local is None else round(gr.n_lim_local, 2),
        "max_depth_mm": float(gr.depth.max()),
        "d_max_mm": gr.d_max,
    }
    return doc
