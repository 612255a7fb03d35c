"""The whole job, one way: part -> embed -> solid -> slice -> toolpaths -> G-code.

Each stage lives in its own module; this one only runs them in order and
reports progress, so the CLI commands (`slice`, `export`, `print`) share it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .part import Part, part_from_dict

Progress = Callable[[str], None]
VALIDATE_TOL_MM = 0.05


def _quiet(_: str) -> None:
    pass


@dataclass
class SliceResult:
    gcode: str
    part: Part                   # the part as sliced (embedded)
    layers: list                 # slicer.layer.Layer, part coordinates
    stats: object                # gcode.GcodeStats
    placement: object            # gcode.Placement
    seconds: dict = field(default_factory=dict)   # stage -> wall time


def embedded(part: Part, progress: Progress = _quiet, *, until_readable: bool = False) -> Part:
    """The part with its QR code grooved in (unchanged if it has none, or has
    it embedded already)."""
    if part.qr is None or part.qr.embedded is not None:
        return part
    emb = embed_code(part, progress, until_readable=until_readable)
    base = part.path.parent if part.path else None
    return part_from_dict(emb.document, file=str(part.path or "<part>"), base_dir=base,
                          geometry=False)


def embed_code(part: Part, progress: Progress = _quiet, *, until_readable: bool = False):
    """The Embedding of the part's code: by ob_lim alone (the paper), or,
    with until_readable, offset on until the rendered code decodes."""
    say = lambda s: progress(f"embed: {s}")
    if until_readable:
        from .check.decode import embed_until_readable
        emb, _ = embed_until_readable(part, progress=say)
        return emb
    from .embed.pipeline import embed
    return embed(part, progress=say)


def solid_spec(part: Part):
    from .solid import SolidSpec
    return SolidSpec.from_part(part)


def slice_part(part: Part, progress: Progress = _quiet, *,
               until_readable: bool = False) -> SliceResult:
    from .gcode import gcode_from_layers
    from .slicer.layer import make_layers
    from .slicer.planes import layer_planes, mid_heights
    from .slicer.section import Slicer
    from .solid import build_solid

    seconds: dict[str, float] = {}
    t = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal t
        now = time.perf_counter()
        seconds[stage] = now - t
        t = now

    part = embedded(part, progress, until_readable=until_readable)
    lap("embed")
    spec = solid_spec(part)
    # The mesh only validates the solid (manifold3d) and bounds it: the layers
    # come from the surfaces themselves, so a coarse tolerance does.
    solid = build_solid(spec, VALIDATE_TOL_MM)
    lo, hi = solid.bbox
    progress(f"solid: {len(solid.mesh.faces)} triangles, volume {solid.volume:.0f} mm^3, valid")
    lap("solid")
    profile = part.profile
    planes = layer_planes(profile, float(hi[2] - lo[2]))
    zs = float(lo[2]) + np.asarray(mid_heights(planes))
    progress(f"slice: {len(planes)} layers of {profile.process.layer_height_mm:g} mm")
    regions = Slicer(spec, profile.process.chord_tol_mm).sections(zs)
    layers = make_layers(planes, regions, z0=float(lo[2]))
    lap("slice")
    res = gcode_from_layers(layers, profile, name=part.name)
    lap("toolpaths+gcode")
    progress(f"G-code: {res.stats.layer_count} layers, ~{res.stats.time_s / 60:.0f} min, "
             f"{res.stats.filament_g:.1f} g filament")
    return SliceResult(res.text, part, layers, res.stats, res.placement, seconds)
