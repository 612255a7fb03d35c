"""`qr3d export part.json -o part.stl|part.3mf [--tol MM]`: the (embedded) solid for other slicers."""

from __future__ import annotations

import argparse

from .common import add_part_arguments, load_part, positive_float, progress


def arguments(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    p.add_argument("-o", "--output", required=True, help="part.stl or part.3mf")
    p.add_argument("--tol", type=positive_float("a chord tolerance in mm"), default=None,
                   help="chord tolerance in mm (default 0.01)")


def run(args: argparse.Namespace) -> int:
    from ..export import export_format, export_solid
    from ..pipeline import checked_solid, embedded
    from ..solid import DEFAULT_TOL_MM

    fmt = export_format(args.output)          # a bad name fails before any work
    part = embedded(load_part(args, outputs=[args.output]), progress)
    solid = checked_solid(part, args.tol or DEFAULT_TOL_MM)
    export_solid(solid, args.output, fmt)
    progress(f"wrote {args.output}: {len(solid.mesh.faces)} triangles")
    return 0
