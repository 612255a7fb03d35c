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
    """The part file positional, --set and the bare-STEP options, as every
    part command takes them."""
    p.add_argument("part", help="the part file (qr3d-part/1 JSON; '-' reads stdin), or a STEP "
                                "file (.step/.stp) with the code given by the options below")
    add_set_argument(p)
    g = p.add_argument_group("a bare STEP file (part-format.md, \"STEP geometry\")")
    g.add_argument("--data", help="the code's data (qr.data)")
    g.add_argument("--at", metavar="X,Y,Z", type=_numbers,
                   help="the code's centre: a point within 1 mm of a face (qr.at.point), or U,V "
                        "on the face --surface names (qr.at.uv)")
    g.add_argument("--surface", metavar="face:N", help="the face for the code (default: the "
                                                       "face nearest --at)")
    g.add_argument("--module-mm", type=positive_float("a module size in mm"),
                   help="the module size l_m (default alpha x the printer's resolution)")
    g.add_argument("--ecc", choices=("L", "M", "Q", "H"), help="error correction (default M)")
    g.add_argument("--rotate-deg", type=finite_float("an angle in degrees", 1e6),
                   help="the code's rotation about its axis (default 0)")
    g.add_argument("--ob-lim", type=_ob_lim, help="the obscurance limit Ob_lim (default 0.15)")
    g.add_argument("--profile", help=f"the printer profile (default {DEFAULT_PROFILE})")


DEFAULT_PROFILE = "zortrax-m200-abs"
STEP_SUFFIXES = (".step", ".stp")
# option -> the qr field it sets, for a bare STEP file
_QR_OPTIONS = {"data": "data", "surface": "surface", "module_mm": "module_mm", "ecc": "ecc",
               "rotate_deg": "rotate_deg", "ob_lim": "ob_lim"}


def _numbers(text: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        nums = tuple(float(x) for x in parts)
    except ValueError:
        nums = ()
    if len(nums) not in (2, 3) or not all(math.isfinite(x) and abs(x) < 1e5 for x in nums):
        raise argparse.ArgumentTypeError(f"must be X,Y,Z (mm) or U,V: finite numbers, not {text!r}")
    return nums


def _ob_lim(text: str) -> float:
    x = _number(text, float, "a number in (0, 1)")
    if not 0 < x < 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), not {text!r}")
    return x


def is_step(path: str) -> bool:
    return path.lower().endswith(STEP_SUFFIXES)


def _options_qr(args: argparse.Namespace) -> dict | None:
    """The `qr` the bare-STEP options give (None: no --data)."""
    given = [opt for opt in (*_QR_OPTIONS, "at") if getattr(args, opt, None) is not None]
    if not given:
        return None
    flag = "--" + given[0].replace("_", "-")
    if args.data is None:
        raise QR3DError(args.part, None, f"{flag} needs --data (the code's data)")
    if args.at is None:
        raise QR3DError(args.part, None, "--data needs --at X,Y,Z (the code's centre)")
    qr = {field: getattr(args, opt) for opt, field in _QR_OPTIONS.items()
          if getattr(args, opt) is not None}
    qr["at"] = {"point" if len(args.at) == 3 else "uv": list(args.at)}
    return qr


def load_part(args: argparse.Namespace, *, geometry: bool = True, outputs=(), inputs=()):
    """Read args.part with args.sets, printing the reader's warnings.  A bare
    STEP file stands for a part file with that geometry (partfile.step_document).

    outputs: the command's output paths, checked before the part is read (a bad
    name fails at once) and again once it is: none may be a file the run reads
    (the part file, its STEP file, its profile file, or any of inputs: (path, what))."""
    from pathlib import Path

    from ..atomic import check_outputs
    from ..partfile import part_from_dict, read_part, step_document
    from ..pipeline import check_start_gcode
    outputs, inputs = list(outputs), list(inputs)
    check_outputs(outputs, [(args.part, _file_kind(args.part))] + inputs)
    if is_step(args.part):
        qr = _options_qr(args)
        doc = step_document(args.part, qr=qr, profile=args.profile or DEFAULT_PROFILE)
        p = Path(args.part)
        part = part_from_dict(doc, file=args.part, base_dir=p.resolve().parent, sets=args.sets,
                              path=p, geometry=geometry)
    else:
        extra = [opt for opt in (*_QR_OPTIONS, "at", "profile") if getattr(args, opt, None) is not None]
        if extra:
            flag = "--" + extra[0].replace("_", "-")
            raise QR3DError(args.part, None, f"{flag} applies to a bare STEP file; a part file "
                            f"says it in its own fields (qr, profile)")
        part = read_part(args.part, sets=args.sets, geometry=geometry)
    for w in part.warnings:
        warn(w)
    check_outputs(outputs, part_inputs(part) + inputs)
    check_start_gcode(part.profile)     # before any work, and `validate` says it too
    return part


def _file_kind(path: str) -> str:
    return "the STEP file" if is_step(path) else "the part file"


def part_inputs(part) -> list[tuple[str, str]]:
    """(path, what) of the files a loaded part was read from, which no output may
    replace: the part file, its STEP file, its profile file."""
    from pathlib import Path

    from ..profile import is_bundled_name
    files = []
    if part.path is not None:
        files.append((str(part.path), _file_kind(str(part.path))))
    if part.is_step:
        step = Path(part.solid.file)
        if not step.is_absolute():
            step = (Path.cwd() if part.path is None else part.path.resolve().parent) / step
        files.append((str(step), "the part's STEP file"))
    if not is_bundled_name(part.profile_ref):
        files.append((part.profile.origin, "the part's profile file"))
    return files


def add_until_readable(p: argparse.ArgumentParser) -> None:
    p.add_argument("--until-readable", action="store_true",
                   help="keep offsetting (global, then local, within qr.max_offsets) until "
                        "the rendered code decodes, instead of trusting ob_lim alone")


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
