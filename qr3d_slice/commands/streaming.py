"""The printer connection options of `print` and `stream`, and the report
of a finished job.  The printer host itself is the `printer` library; its
errors go to `cli.main` like every other error family."""

from __future__ import annotations

import argparse

from .common import positive_float, positive_int, progress, warn


def add_stream_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("printer connection")
    g.add_argument("--port", required=True,
                   help="serial device (/dev/ttyACM0, COM3) or pyserial URL; "
                        "sim://?speed=100 is a simulated Marlin printer")
    g.add_argument("--baud", type=positive_int("a baud rate"), default=None,
                   help="baud rate (default: the printer profile's, 250000 for the Zortrax M200)")
    g.add_argument("--fast", action="store_true",
                   help="keep two lines in flight (faster on slow links; see docs/printer.md "
                        "for what it cannot guarantee under line noise)")
    g.add_argument("--resume-from-line", type=positive_int("a command line number"), default=1,
                   metavar="N",
                   help="start with G-code command line N (lines counted from 1 after removing "
                        "comments and blank lines, as in the error messages)")
    g.add_argument("--log", metavar="FILE", help="append a timestamped transcript of the link to FILE")
    g.add_argument("--timeout", type=positive_float("a time in seconds"), default=10.0, metavar="S",
                   help="seconds of silence before the host re-synchronises (default 10)")
    g.add_argument("--z-unmoved", action="store_true",
                   help="resuming after a board reset: you confirm the head and bed did not move, "
                        "so Z is set to the last height instead of refusing (docs/printer.md)")


def send(lines: list[str], args: argparse.Namespace, *, profile, source: str) -> int:
    """Stream lines to args.port with the options given, every command first
    checked against the profile's printer (its limits, its default baud); 0
    once all are sent."""
    from printer import StreamOptions, stream
    from printer.progress import hms
    from printer.safety import limits_of

    options = StreamOptions(baud=args.baud or profile.printer.baud, fast=bool(args.fast),
                            resume_from_line=args.resume_from_line, log=args.log,
                            timeout=args.timeout, z_unmoved=bool(args.z_unmoved),
                            limits=limits_of(profile.printer))
    report = stream(lines, args.port, options, source=source)
    extra = ""
    if report.resends or report.recoveries:
        extra = f"; {report.resends} resend request(s), {report.recoveries} re-synchronisation(s)"
    progress(f"sent {report.lines_sent} lines from {source} in {hms(report.seconds)}{extra}")
    for a in report.anomalies:
        warn(a)
    return 0
