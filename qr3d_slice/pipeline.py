"""The whole job, one way: part -> embed -> solid -> slice -> toolpaths -> G-code.

Each stage lives in its own module and hands the next a small typed value;
this module only runs them in order, reports progress and times them, so
the commands (`embed`, `check`, `slice`, `export`, `print`) share one chain.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from .errors import QR3DError
from .model import Part
from .parallel import one_blas_thread

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


@dataclass
class SliceResult:
    gcode: str
    part: Part                   # the part as sliced (embedded)
    layers: list                 # slicer.layer.Layer, part coordinates
    plan: object                 # slicer.layer.PrintPlan
    stats: object                # gcode.GcodeStats
    placement: object            # gcode.Placement
    seconds: dict = field(default_factory=dict)   # stage -> wall time


@one_blas_thread
def embed_code(part: Part, progress: Progress = _quiet, *, until_readable: bool = False,
               memo=None):
    """The Embedding of the part's code: grooved until ob_lim is met (the
    paper), or, with until_readable, offset on until the rendered code decodes."""
    from .embed.pipeline import embed
    accept = None
    if until_readable:
        from .check.decode import embedding_reads
        accept = embedding_reads
    from .errors import QR3DError
    try:
        return embed(part, progress=lambda s: progress(f"embed: {s}"), accept=accept, memo=memo)
    except QR3DError as e:          # the code does not fit: say in which part
        raise e.located(part.file) from None


def embedded(part: Part, progress: Progress = _quiet, *, until_readable: bool = False,
             memo=None) -> Part:
    """The part with its QR code grooved in (unchanged if it has none, or has
    it embedded already)."""
    if part.qr is None or part.qr.embedded is not None:
        return part
    return embed_code(part, progress, until_readable=until_readable, memo=memo).part


@one_blas_thread
def checked_solid(part: Part, tol: float, progress: Progress = _quiet):
    """The part's solid as a watertight mesh that manifold3d accepts: its
    surfaces tessellated, or its STEP B-rep meshed by Open CASCADE."""
    from .solid import brep_solid, build_solid
    solid = brep_solid(part.solid, tol) if part.is_step else build_solid(part.solid_spec(), tol)
    progress(f"solid: {len(solid.mesh.faces)} triangles, volume {solid.volume:.0f} mm^3, valid")
    return solid


def check_printable(gcode: str, profile, *, source: str) -> None:
    """The finished G-code read back as the printer host reads it and checked
    against the printer's limits (printer.safety): the writer checks its
    toolpaths, this also the profile's start and end G-code, which a part's
    overrides may change.  printer.JobError (exit 2) names the line."""
    from printer.gcode import parse_job
    from printer.safety import check_job, limits_of
    check_job(parse_job(gcode.splitlines()), limits_of(profile.printer), source=source)


def check_start_gcode(profile) -> None:
    """The profile's start G-code against the printer's limits, before any work
    (called where a command reads its part: the command line, a batch, OctoPrint).

    It is the written file's first motion block (only heater targets and M107
    come before it), so this reads it exactly as check_printable will read the
    finished file.  The end G-code runs from wherever the last layer ends:
    only the finished file can be checked there.  QR3DError names where the
    start G-code was set (the profile file, a part's overrides, --set)."""
    from printer.gcode import GcodeError, parse_job
    from printer.safety import JobError, check_job, limits_of
    file, path = profile.origins.get("printer.start_gcode", (profile.origin or None, "printer.start_gcode"))
    try:
        check_job(parse_job(profile.printer.start_gcode.splitlines()), limits_of(profile.printer),
                  source="start G-code")
    except JobError as e:
        raise QR3DError(file, path, str(e)) from None
    except GcodeError as e:
        raise QR3DError(file, path, f"start G-code: {e}") from None


@one_blas_thread
def slice_part(part: Part, progress: Progress = _quiet, *,
               until_readable: bool = False, memo=None) -> SliceResult:
    """``memo`` (a qr3d_slice.memo.Memo, kept across calls): reuse what an
    earlier slice of the same part computed from the same inputs -- the
    placement of a code of the same size, the patches and layers its grooves
    do not reach (a batch of codes).  The result is the same without it."""
    from .gcode import write_gcode
    from .slicer.slicing import slice_solid
    from .slicer.toolpaths import build_toolpaths, code_square

    seconds: dict[str, float] = {}
    t = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal t
        now = time.perf_counter()
        seconds[stage] = now - t
        t = now

    part = embedded(part, progress, until_readable=until_readable, memo=memo)
    lap("embed")
    profile = part.profile
    if part.is_step:
        # Open CASCADE checked the B-rep when it was read and when the code
        # went in; its exact faces bound it
        from .brep import bounds
        from .slicer.brep_slicing import slice_brep
        lo, hi = bounds(part.solid.brep)
        lap("solid")
        layers = slice_brep(part, profile, (float(lo[2]), float(hi[2])))
    else:
        # No mesh: the layers come from the surfaces themselves, and the part
        # reader has checked that they close (part_checks); the slicer bounds
        # the solid from its own grids.  `export` still meshes and validates.
        lap("solid")
        layers = slice_solid(part.solid_spec(), profile, memo=memo)
    progress(f"slice: {len(layers)} layers of {profile.process.layer_height_mm:g} mm")
    lap("slice")
    plan = build_toolpaths(layers, profile, avoid=code_square(part), memo=memo)   # seams off the code
    lap("toolpaths")
    res = write_gcode(plan, profile, name=part.name)
    check_printable(res.text, profile, source=part.name)
    lap("gcode")
    progress(f"G-code: {res.stats.layer_count} layers, ~{res.stats.time_s / 60:.0f} min, "
             f"{res.stats.filament_g:.1f} g filament")
    return SliceResult(res.text, part, layers, plan, res.stats, res.placement, seconds)
