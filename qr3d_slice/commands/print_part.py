"""`qr3d print part.json --port PORT`: embed (if not yet), slice, stream to a printer."""

from __future__ import annotations

import argparse

from ..atomic import atomic_write
from .common import add_part_arguments, add_until_readable, load_part, progress
from .streaming import add_stream_arguments, send


def arguments(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    add_until_readable(p)
    p.add_argument("--gcode", help="also keep the G-code in this file")
    add_stream_arguments(p)


def run(args: argparse.Namespace) -> int:
    from ..pipeline import slice_part
    part = load_part(args, outputs=[args.gcode, args.log])
    res = slice_part(part, progress, until_readable=args.until_readable)
    if args.gcode:
        atomic_write(args.gcode, res.gcode)
    return send(res.gcode.splitlines(), args, profile=res.part.profile,
                source=f"{part.name} ({args.part})")
