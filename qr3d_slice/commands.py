"""CLI commands for the job: `slice`, `export`, `print`, `stream`.

Each computes everything first and writes last (atomically), so a failed
run leaves no half-written file.
"""

from __future__ import annotations

import argparse
import sys

from .atomic import atomic_write
from .cli import add_part_arguments, load_part


def _progress(s: str) -> None:
    print(f"qr3d: {s}", file=sys.stderr, flush=True)


def add_until_readable(p: argparse.ArgumentParser) -> None:
    p.add_argument("--until-readable", action="store_true",
                   help="keep offsetting (global, then local, within qr.max_offsets) until "
                        "the rendered code decodes, instead of trusting ob_lim alone")


def slice_cmd_args(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    add_until_readable(p)
    p.add_argument("-o", "--output", required=True, help="the G-code file ('-' for stdout)")


def slice_cmd(args: argparse.Namespace) -> int:
    from .pipeline import slice_part
    res = slice_part(load_part(args), _progress, until_readable=args.until_readable)
    atomic_write(args.output, res.gcode)
    pl = res.placement
    _progress(f"placed the part at +({pl.dx:.2f}, {pl.dy:.2f}, {pl.dz:.2f}) mm on the bed; "
              f"wrote {args.output}")
    return 0


def export_cmd_args(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    p.add_argument("-o", "--output", required=True, help="part.stl or part.3mf")
    p.add_argument("--tol", type=float, default=None, help="chord tolerance in mm")


def export_cmd(args: argparse.Namespace) -> int:
    from .export import export_solid
    from .pipeline import embedded, solid_spec
    from .solid import DEFAULT_TOL_MM, build_solid
    part = embedded(load_part(args), _progress)
    solid = build_solid(solid_spec(part), args.tol or DEFAULT_TOL_MM)
    export_solid(solid, args.output)
    _progress(f"wrote {args.output}: {len(solid.mesh.faces)} triangles")
    return 0


def print_cmd_args(p: argparse.ArgumentParser) -> None:
    from printer.cli import add_stream_arguments
    add_part_arguments(p)
    add_until_readable(p)
    p.add_argument("--gcode", help="also keep the G-code in this file")
    add_stream_arguments(p)


def print_cmd(args: argparse.Namespace) -> int:
    from printer.cli import run_stream
    from .pipeline import slice_part
    part = load_part(args)
    res = slice_part(part, _progress, until_readable=args.until_readable)
    if args.gcode:
        atomic_write(args.gcode, res.gcode)
    return run_stream(res.gcode.splitlines(), args, default_baud=part.profile.printer.baud,
                      source=f"{part.name} ({args.part})")


def stream_cmd_args(p: argparse.ArgumentParser) -> None:
    from printer.cli import add_stream_arguments
    p.add_argument("gcode", help="the G-code file to stream")
    p.add_argument("--profile", default="zortrax-m200-abs", help="profile for the default baud")
    add_stream_arguments(p)


def stream_cmd(args: argparse.Namespace) -> int:
    from printer.cli import run_stream
    from .errors import QR3DError
    from .profile import load_profile
    try:
        with open(args.gcode, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as err:
        raise QR3DError(args.gcode, None, f"cannot read: {err.strerror}") from None
    baud = load_profile(args.profile).printer.baud
    return run_stream(lines, args, default_baud=baud, source=args.gcode)
