"""`qr3d stream part.gcode --port PORT [--profile NAME]`: stream a G-code file."""

from __future__ import annotations

import argparse

from ..atomic import check_outputs
from .common import read_text
from .streaming import add_stream_arguments, send


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("gcode", help="the G-code file to stream")
    p.add_argument("--profile", default="zortrax-m200-abs",
                   help="the printer's profile: its limits every command is checked against, "
                        "and its baud (default: the bundled Zortrax M200)")
    add_stream_arguments(p)


def run(args: argparse.Namespace) -> int:
    from ..profile import load_profile
    profile = load_profile(args.profile)
    check_outputs([args.log], [(args.gcode, "the G-code"), (profile.origin, "the profile file")])
    return send(read_text(args.gcode, "G-code").splitlines(), args,
                profile=profile, source=args.gcode)
