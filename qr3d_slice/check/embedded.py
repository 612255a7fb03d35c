"""The check's scenes of an embedding: the one place the check reads the
embedding's objects.

* `scene_from_embedding`: an `Embedding` in memory (the embedding's own
  height field over the code, the ungrooved surface beyond; or another
  grooved middle patch);
* `scene_of_embedded`: an embedded part, rebuilt from its surfaces and its
  `qr.embedded` record (frame, module size, code patch), with
  `table_of_embedded` for the Table 1 figures that record holds.
"""

from __future__ import annotations

import numpy as np

from ..errors import QR3DError
from ..embed.frame import QRFrame
from ..embed.grid import CodeGrid
from .scene import Scene, field_from_patches


def _frame_of(e) -> QRFrame:
    vec = [e.frame_origin, e.frame_x, e.frame_y, e.frame_k]
    if any(v is None for v in vec):
        raise QR3DError(None, "qr.embedded", "the embedded part lacks its frame "
                        "(frame_origin, frame_x, frame_y, frame_k)")
    try:
        vec = [np.asarray(v, float) for v in vec]
    except (TypeError, ValueError):
        vec = [np.full(1, np.nan)]
    if any(v.shape != (3,) or not np.isfinite(v).all() for v in vec):
        raise QR3DError(None, "qr.embedded", "frame_origin/x/y/k must be 3 finite numbers each")
    return QRFrame(*vec)


def table_of_embedded(part) -> dict:
    """The Table 1 figures an embedded part records (no time)."""
    e = part.qr.embedded
    return {"model": part.name, "modules": f"{e.modules}x{e.modules}",
            "ob_lim": part.qr.ob_lim, "global_offsets": e.global_offsets,
            "n_lim_percent": e.n_lim_percent, "n_offmax": part.qr.local_offsets,
            "n_lim_local_percent": e.n_lim_local_percent, "time_s": None,
            "max_depth_mm": e.max_depth_mm}


def scene_of_embedded(part) -> Scene:
    """The scene of an embedded part, rebuilt from its surfaces and the
    embedding's record (frame, module size, code patch)."""
    from ..model import CompositeSurface, surface_patches
    from ..embed.groove import D_MAX_MM, N_RAYS

    q = part.qr
    if q is None:
        raise QR3DError(None, "qr", "the part has no QR code to check")
    e = q.embedded
    if e is None:
        raise QR3DError(None, "qr.embedded", "the code is not embedded yet")
    frame = _frame_of(e)
    try:
        lm = float(e.module_mm)
        n = int(e.modules)
    except (TypeError, ValueError):
        raise QR3DError(None, "qr.embedded", "the embedded part lacks module_mm / modules") from None
    grid = CodeGrid(q.matrix(), lm)
    if grid.n != n:
        raise QR3DError(None, "qr.embedded.modules", f"the code of qr.data has {grid.n} modules, "
                        f"the embedded one {n}")
    surf = part.surfaces[q.surface]
    patches = list(surface_patches(surf))
    if isinstance(surf, CompositeSurface):
        cp = 2 if e.code_patch is None else e.code_patch
        if not isinstance(cp, int) or isinstance(cp, bool) or not 0 <= cp < len(patches):
            raise QR3DError(None, "qr.embedded.code_patch", f"no patch {cp!r} in surface {q.surface!r}")
    fld = field_from_patches(patches, frame, grid)
    d_max = float(e.d_max_mm or D_MAX_MM)
    return Scene(grid, frame, fld, q.data, d_max, N_RAYS, part.name, "surface",
                 table_of_embedded(part))


def scene_from_embedding(emb, data: str, *, name: str = "", report: dict | None = None,
                         middle=None) -> Scene:
    """The scene of an Embedding (optionally with another grooved middle patch)."""
    from ..embed.groove import N_RAYS
    if middle is None:
        # the embedding's own field over the code, the ungrooved surface beyond
        # (grooving moves only the code's control points)
        fld = field_from_patches([emb.original], emb.frame, emb.grid, known=emb.grooves.field)
    else:
        fld = field_from_patches(emb.refined.patches(middle), emb.frame, emb.grid)
    return Scene(emb.grid, emb.frame, fld, data, emb.grooves.d_max or 1000.0, N_RAYS, name,
                 "surface", report)
