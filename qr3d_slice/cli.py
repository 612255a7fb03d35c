"""The ``qr3d`` command line: parse, dispatch to a command, map errors.

Commands come from one table, `qr3d_slice.commands.COMMANDS`; only the
module of the command being run is imported.  Every error family has one
exit status and one message form, here and nowhere else:

* bad input (QR3DError, an unreadable file, a G-code job or port the
  printer host refuses before sending): ``qr3d: error: FILE: PATH: what``, 2;
* the print failed once streaming (printer.JobFailed): 1;
* Ctrl-C: 130 (while printing, after the heaters are turned off);
* a command's own verdict (``qr3d check``: 3 when the code does not read);
* anything else is a bug: ``qr3d: internal error: ...``, 1 (QR3D_DEBUG=1
  shows the traceback).  No input makes a traceback.

Warnings, the stages' Python warnings included, are ``qr3d: warning: ...``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from typing import Sequence

from . import __version__
from .commands import COMMANDS
from .errors import QR3DError

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _command_name(argv: Sequence[str]) -> str | None:
    """The first argument that is not an option: the subcommand, if any."""
    for a in argv:
        if a == "--":
            return None
        if not a.startswith("-"):
            return a
    return None


def command_module(name: str):
    """The module of a command (``run`` and ``arguments``)."""
    return importlib.import_module(f"{__package__}.commands.{COMMANDS[name][1]}")


class _Parser(argparse.ArgumentParser):
    """Usage errors in the form of every other error (exit status 2)."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"qr3d: error: {message} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `only`, just that command's module is imported."""
    parser = _Parser(
        prog="qr3d", description="Slice and print parts carrying a 3D QR code grooved into"
                                 " their B-spline surfaces.")
    parser.add_argument("--version", action="version", version=f"qr3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, _) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            mod = command_module(name)
            mod.arguments(sp)
            sp.set_defaults(_run=mod.run)
    return parser


def _error(message: str) -> None:
    print(f"qr3d: error: {message}", file=sys.stderr)


def _warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings from the stages (SectionWarning, ...) go out as every
    other warning does."""
    from .commands.common import warn
    warn(str(message))


def main(argv: Sequence[str] | None = None) -> int:
    with warnings.catch_warnings():
        warnings.showwarning = _warning
        return _main(list(sys.argv[1:] if argv is None else argv))


def _main(argv: list[str]) -> int:
    import printer   # its error family (the host imports no more than pyserial)

    try:
        name = _command_name(argv)
        parser = build_parser(name if name in COMMANDS else None)
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:          # --help, --version, usage errors (status 2)
            return int(e.code or 0) if not isinstance(e.code, str) else EXIT_BAD_INPUT
        if not getattr(args, "_run", None):
            parser.print_help(sys.stderr)
            return EXIT_BAD_INPUT
        return int(args._run(args) or 0)
    except (QR3DError, printer.JobError, printer.PortError) as e:
        _error(str(e))
        return EXIT_BAD_INPUT
    except printer.JobFailed as e:
        _error(str(e))
        return EXIT_INTERNAL
    except printer.StreamInterrupted as e:
        # the host said "interrupted: stopped sending; ..." when Ctrl-C came
        if not e.heaters_confirmed:
            print("qr3d: warning: the printer did not confirm heaters off; check it", file=sys.stderr)
        if e.where:
            print(f"qr3d: {e.where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader went away (qr3d ... | head): stop quietly, and keep the
        # interpreter from complaining when it flushes stdout at exit
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_OK
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        _error(f"{where}{e.strerror or e}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("qr3d: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # a bug, not bad input: say so briefly
        if os.environ.get("QR3D_DEBUG"):
            raise
        print(f"qr3d: internal error: {type(e).__name__}: {e} (QR3D_DEBUG=1 shows where)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
