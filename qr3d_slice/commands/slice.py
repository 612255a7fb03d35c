"""`qr3d slice part.json -o part.gcode`: embed (if not yet), slice, write G-code."""

from __future__ import annotations

import argparse

from ..atomic import atomic_write
from .common import add_part_arguments, add_until_readable, load_part, progress


def arguments(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    add_until_readable(p)
    p.add_argument("-o", "--output", required=True, help="the G-code file ('-' for stdout)")


def run(args: argparse.Namespace) -> int:
    from ..pipeline import slice_part
    part = load_part(args, outputs=[args.output])
    res = slice_part(part, progress, until_readable=args.until_readable)
    atomic_write(args.output, res.gcode)
    pl = res.placement
    progress(f"placed the part at +({pl.dx:.2f}, {pl.dy:.2f}, {pl.dz:.2f}) mm on the bed; "
             f"wrote {args.output}")
    return 0
