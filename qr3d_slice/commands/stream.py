"""`qr3d stream part.gcode --port PORT [--profile NAME]`: stream a G-code file."""

from __future__ import annotations

import argparse

from ..atomic import check_outputs
from .common import read_text
from .streaming import add_stream_arguments, send


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("gcode", help="the G-code file to stream")
    p.add_argument("--profile", default="zortrax-m200-abs", help="profile for the default baud")
    add_stream_arguments(p)


def run(args: argparse.Namespace) -> int:
    from ..profile import load_profile
    check_outputs([args.log])
    baud = load_profile(args.profile).printer.baud
    return send(read_text(args.gcode, "G-code").splitlines(), args, default_baud=baud,
                source=args.gcode)
