"""``python -m printer FILE --port PORT``: stream a G-code file to a Marlin printer."""
from __future__ import annotations

import argparse
import sys

from .cli import EXIT_INTERRUPTED, EXIT_USAGE, add_stream_arguments, run_stream

# The Zortrax M200's Marlin build runs at 250000 baud (profiles/zortrax-m200-abs.toml).
DEFAULT_BAUD = 250000


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m printer",
                                     description="Stream a G-code file to a Marlin printer.")
    parser.add_argument("file", help="G-code file ('-' for standard input)")
    add_stream_arguments(parser)
    args = parser.parse_args(argv)
    try:
        if args.file == "-":
            lines = sys.stdin.read().splitlines()
        else:
            with open(args.file, encoding="utf-8", errors="replace") as fh:
                lines = fh.read().splitlines()
    except OSError as e:
        print(f"qr3d: error: cannot read {args.file}: {e.strerror or e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    return run_stream(lines, args, default_baud=DEFAULT_BAUD, source=args.file)


if __name__ == "__main__":
    sys.exit(main())
