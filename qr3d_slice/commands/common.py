"""What every command shares: the part arguments, reading the part, and
the one way warnings and progress go out (stderr)."""

from __future__ import annotations

import argparse
import math
import sys

from ..errors import QR3DError


def warn(message: str) -> None:
    """The one way a warning goes out (cli.main sends Python warnings here too)."""
    print(f"qr3d: warning: {message}", file=sys.stderr)


def progress(message: str) -> None:
    print(f"qr3d: {message}", file=sys.stderr, flush=True)


def add_set_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a profile setting (value in TOML syntax), e.g."
                        " --set process.layer_height_mm=0.19; repeatable")


def add_part_arguments(p: argparse.ArgumentParser) -> None:
    """The part file positional and --set, as every part command takes them."""
    p.add_argument("part", help="the part file (qr3d-part/1 JSON; '-' reads stdin)")
    add_set_argument(p)


def add_until_readable(p: argparse.ArgumentParser) -> None:
    p.add_argument("--until-readable", action="store_true",
                   help="keep offsetting (global, then local, within qr.max_offsets) until "
                        "the rendered code decodes, instead of trusting ob_lim alone")


def load_part(args: argparse.Namespace, *, geometry: bool = True):
    """Read args.part with args.sets, printing the reader's warnings."""
    from ..partfile import read_part
    part = read_part(args.part, sets=args.sets, geometry=geometry)
    for w in part.warnings:
        warn(w)
    return part


# ---------------------------------------------------------------- numbers
# Each numeric option is checked where it is parsed: argparse reports a bad
# value as `qr3d: error: argument --timeout: ...` with exit status 2.

def _number(text: str, kind, what: str):
    try:
        x = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, not {text!r}") from None
    if isinstance(x, float) and not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be {what}, not {text!r}")
    return x


def positive_float(what: str):
    """An argparse type: a finite number > 0 (what: "a time in seconds", ...)."""
    def parse(text: str) -> float:
        x = _number(text, float, f"{what} > 0")
        if not x > 0:
            raise argparse.ArgumentTypeError(f"must be {what} > 0, not {text!r}")
        return x
    return parse


def positive_int(what: str):
    def parse(text: str) -> int:
        x = _number(text, int, f"{what} (an integer >= 1)")
        if x < 1:
            raise argparse.ArgumentTypeError(f"must be {what} (an integer >= 1), not {text!r}")
        return x
    return parse


def finite_float(what: str, limit: float):
    """A finite number with |x| < limit."""
    def parse(text: str) -> float:
        x = _number(text, float, what)
        if not abs(x) < limit:
            raise argparse.ArgumentTypeError(f"must be {what} within (-{limit:g}, {limit:g}),"
                                             f" not {text!r}")
        return x
    return parse


def read_text(path: str, what: str = "file") -> str:
    """A text file's contents; QR3DError naming it when it cannot be read."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read()
    except OSError as err:
        raise QR3DError(path, None, f"cannot read the {what}: {err.strerror or err}") from None
