"""The ``qr3d`` command.

Subcommands come from one table, COMMANDS: name -> (help, "module:function").
The function takes the parsed arguments and returns the exit status; an
optional ``<function>_args(parser)`` in the same module adds its arguments.
Only the module of the command being run is imported, so a slow stage does
not slow down ``qr3d validate``.  Adding a command is one function (plus its
``_args``) and one line in COMMANDS.

Every QR3DError becomes ``qr3d: error: FILE: PATH: message`` on stderr with
exit status 2; warnings are ``qr3d: warning: ...``; Ctrl-C exits 130.  No
input makes a traceback: an unexpected exception is reported as an internal
error (exit 1; QR3D_DEBUG=1 shows the traceback).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Callable, Sequence

from . import __version__
from .errors import QR3DError

# name -> (one-line help, "module:function")
COMMANDS: dict[str, tuple[str, str]] = {
    "validate": ("check a part file and print a summary", "qr3d_slice.cli:validate"),
    "profiles": ("list the bundled profiles, or show one resolved", "qr3d_slice.cli:profiles"),
    "embed": ("groove the part's QR code into its surface", "qr3d_slice.embed.cli:embed_cmd"),
    "slice": ("embed, slice and write G-code", "qr3d_slice.commands:slice_cmd"),
    "export": ("write the (embedded) solid as STL or 3MF", "qr3d_slice.commands:export_cmd"),
    "print": ("embed, slice and stream to a printer", "qr3d_slice.commands:print_cmd"),
    "check": ("render the code as a camera sees it and decode it", "qr3d_slice.check.cli:check_cmd"),
    "stream": ("stream a G-code file to a printer", "qr3d_slice.commands:stream_cmd"),
}

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


# ---------------------------------------------------------------- helpers for commands

def warn(message: str) -> None:
    print(f"qr3d: warning: {message}", file=sys.stderr)


def add_set_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a profile setting (value in TOML syntax), e.g."
                        " --set process.layer_height_mm=0.19; repeatable")


def add_part_arguments(p: argparse.ArgumentParser) -> None:
    """The part file positional and --set, as every part command takes them."""
    p.add_argument("part", help="the part file (qr3d-part/1 JSON; '-' reads stdin)")
    add_set_argument(p)


def load_part(args: argparse.Namespace, *, geometry: bool = True):
    """Read args.part with args.sets, printing the reader's warnings."""
    from .part import read_part
    part = read_part(args.part, sets=args.sets, geometry=geometry)
    for w in part.warnings:
        warn(w)
    return part


def _resolve(target: str) -> tuple[Callable, Callable | None]:
    module, func = target.split(":")
    mod = importlib.import_module(module)
    return getattr(mod, func), getattr(mod, func + "_args", None)


# ---------------------------------------------------------------- validate

def validate_args(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)


def validate(args: argparse.Namespace) -> int:
    import numpy as np
    from .part import CompositeSurface, Slab, surface_patches
    from . import qrcode

    part = load_part(args)
    prof = part.profile
    out = [f"part: {part.name} ({args.part})",
           f"profile: {prof.name} from {prof.origin}" + (" with overrides" if part.overrides else "")
           + (f" and {len(args.sets)} --set" if args.sets else "")]
    out.append("surfaces:")
    for name, s in part.surfaces.items():
        if isinstance(s, CompositeSurface):
            n = sum(p.shape[0] * p.shape[1] for p in s.patches)
            out.append(f"  {name}: composite of {len(s.patches)} patches, {n} control points,"
                       f" {'rational' if s.rational else 'not rational'}")
            for k, p in enumerate(s.patches):
                out.append(f"    patches[{k}]: {_describe_patch(p)}")
        else:
            out.append(f"  {name}: {_describe_patch(s)}")
    if isinstance(part.solid, Slab):
        out.append(f"solid: slab under surface {part.solid.surface!r} down to base_z ="
                   f" {part.solid.base_z:g} mm")
    else:
        out.append(f"solid: closed shell of {len(part.surfaces)} surface(s)")
    pts = np.concatenate([p.control_points.reshape(-1, 3)
                          for s in part.surfaces.values() for p in surface_patches(s)])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    out.append("bounding box of control points: " + ", ".join(
        f"{a} {lo[k]:.4g} .. {hi[k]:.4g}" for k, a in enumerate("xyz")) +
        f" mm (size {' x '.join(f'{x:.4g}' for x in hi - lo)})")
    warnings: list[str] = []
    if part.qr is None:
        out.append("qr: none (the part prints without a code)")
    else:
        q = part.qr
        n = q.modules
        lm, how = q.module_size(prof)
        chosen = "as given" if q.version else f"the smallest for ECC {q.ecc}"
        out.append(f"qr: {len(q.data)} characters, {qrcode.qr_mode(q.data, q.ecc, q.symbol_version)}"
                   f" mode, ECC {q.ecc}, version {q.symbol_version} ({chosen})")
        out.append(f"  modules: {n} x {n}")
        out.append(f"  module size l_m: {lm:.4g} mm ({how})")
        out.append(f"  code size: {n} x {lm:.4g} = {n * lm:.4g} mm square (without quiet zone)")
        if q.center_uv is not None:
            where = f"patches[{q.center_patch}] of " if isinstance(part.surfaces[q.surface], CompositeSurface) else ""
            out.append(f"  centre: (u, v) = ({q.center_uv[0]:.6g}, {q.center_uv[1]:.6g}) on {where}"
                       f"surface {q.surface!r}" + (" (projected from qr.at.point)" if q.at.point else ""))
        nozzle = prof.printer.nozzle_mm
        if lm < 2 * nozzle:
            warnings.append(f"module size l_m = {lm:.4g} mm is less than 2 x the nozzle"
                            f" ({2 * nozzle:.4g} mm): the grooves may not print cleanly")
        if q.embedded is not None:
            out.append(f"  embedded: {', '.join(f'{k}={v}' for k, v in list(q.embedded.items())[:8])}")
    out.append("ok")
    print("\n".join(out))
    for w in warnings:
        warn(w)
    return EXIT_OK


def _describe_patch(p) -> str:
    (u0, u1), (v0, v1) = p.domain
    return (f"degree ({p.degree[0]}, {p.degree[1]}), {p.shape[0]} x {p.shape[1]} control points,"
            f" {'rational' if p.rational else 'not rational'}, u in [{u0:g}, {u1:g}],"
            f" v in [{v0:g}, {v1:g}]")


# ---------------------------------------------------------------- profiles

def profiles_args(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="profiles_action", metavar="ACTION")
    sub.add_parser("list", help="list the bundled profiles (the default)")
    show = sub.add_parser("show", help="print a profile with --set applied, as TOML")
    show.add_argument("name", help="a bundled profile name or a path to a .toml file")
    add_set_argument(show)


def profiles(args: argparse.Namespace) -> int:
    from .profile import list_profiles, load_profile
    if getattr(args, "profiles_action", None) == "show":
        prof = load_profile(args.name, base_dir=None, sets=args.sets)
        print(f"# {prof.name} from {prof.origin}" + (f", with {len(args.sets)} --set" if args.sets else ""))
        sys.stdout.write(prof.to_toml())
        return EXIT_OK
    for name in list_profiles():
        desc = load_profile(name).description
        print(f"{name}\t{desc}")
    return EXIT_OK


# ---------------------------------------------------------------- main

def _command_name(argv: Sequence[str]) -> str | None:
    """The first argument that is not an option: the subcommand, if any."""
    for a in argv:
        if a == "--":
            return None
        if not a.startswith("-"):
            return a
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `only`, just that command's module is imported."""
    parser = argparse.ArgumentParser(
        prog="qr3d", description="Slice and print parts carrying a 3D QR code grooved into"
                                 " their B-spline surfaces.")
    parser.add_argument("--version", action="version", version=f"qr3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, target) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if only == name:
            run, add_args = _resolve(target)
            if add_args is not None:
                add_args(sp)
            sp.set_defaults(_run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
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
    except QR3DError as e:
        print(f"qr3d: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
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
        print(f"qr3d: error: {where}{e.strerror or e}", file=sys.stderr)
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
