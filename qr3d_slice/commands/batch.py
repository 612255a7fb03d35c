"""`qr3d batch part.json --data serials.csv [--column url] -o out/`: one
embedded, sliced and checked G-code per payload, and out/manifest.csv/.jsonl.

Everything that can be wrong with the input (the part, the list, a payload
that does not fit, the output folder) fails before any work and before the
folder is made: exit 2, nothing written.  Exit 0 when every row's code reads
from its own G-code, 3 when some row did not read or failed (the manifest
says which and why; rerunning retries them and skips what is done).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from pathlib import Path

from .. import __version__
from ..errors import QR3DError
from .common import (DEFAULT_PROFILE, _QR_OPTIONS, _numbers, _ob_lim, _options_qr,
                     add_set_argument, add_until_readable, finite_float, is_step,
                     part_inputs, positive_float, progress, warn)

EXIT_SOME_FAILED = 3


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be a number of worker processes (0: run in this "
                                         f"process), not {text!r}")
    return n


def _version(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if not 1 <= v <= 40:
        raise argparse.ArgumentTypeError(f"must be a QR version from 1 to 40, not {text!r}")
    return v


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("part", help="the part file (qr3d-part/1 JSON), or a STEP file (.step/.stp) "
                                "with the code placed by --at")
    p.add_argument("--data", required=True, metavar="LIST",
                   help="the payloads: a CSV file (.csv; --column picks the payload column, the "
                        "other columns go into the manifest) or a text file, one payload a line")
    p.add_argument("--column", help="the CSV column holding the payloads (default: the only "
                                    "column, or one named payload, data, url or serial)")
    p.add_argument("-o", "--output", required=True, metavar="FOLDER",
                   help="the folder for the G-codes and manifest.csv / manifest.jsonl (made if "
                        "missing; a rerun resumes)")
    p.add_argument("--qr-version", type=_version, metavar="N",
                   help="the QR version of every code (default: qr.version, else the smallest "
                        "that holds each payload)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask cluster (tcp://host:8786) instead of a local one")
    p.add_argument("--workers", type=_workers, metavar="N",
                   help="worker processes of the local cluster (default: one per CPU, at most "
                        "one per row); 0 runs every row in this process, without Dask")
    p.add_argument("--png", action="store_true",
                   help="also write each code's picture as the check's camera saw it")
    p.add_argument("--plate", action="store_true",
                   help="pack as many parts as fit on the printer's bed into each G-code "
                        "(plate-NNNN.gcode), each with its own code; the manifest says which "
                        "payload sits where on which plate")
    p.add_argument("--spacing", type=positive_float("a distance in mm"), metavar="MM",
                   help="with --plate: the gap between two parts' footprints, raft and skirt "
                        "included (default 5 mm)")
    p.add_argument("--require", choices=("any", "all"), default="any",
                   help="a code reads when any (default) / all available detectors read it")
    add_until_readable(p)
    add_set_argument(p)
    g = p.add_argument_group("a bare STEP file (each row's payload is its qr.data)")
    g.add_argument("--at", metavar="X,Y,Z", type=_numbers, help="the code's centre (qr.at)")
    g.add_argument("--surface", metavar="face:N", help="the face for the code")
    g.add_argument("--module-mm", type=positive_float("a module size in mm"), help="l_m")
    g.add_argument("--ecc", choices=("L", "M", "Q", "H"), help="error correction (default M)")
    g.add_argument("--rotate-deg", type=finite_float("an angle in degrees", 1e6),
                   help="the code's rotation about its axis")
    g.add_argument("--ob-lim", type=_ob_lim, help="the obscurance limit Ob_lim")
    g.add_argument("--profile", help=f"the printer profile (default {DEFAULT_PROFILE})")


def _document(args, first_payload: str):
    """(document, base_dir) of the part: the file's JSON, or the document a
    bare STEP file stands for with the first payload as its data."""
    from ..jsonio import load_json_file
    from ..partfile import step_document
    opts = [o for o in (*_QR_OPTIONS, "at", "profile") if o != "data"
            and getattr(args, o, None) is not None]
    if is_step(args.part):
        ns = argparse.Namespace(**vars(args))
        ns.data = first_payload
        doc = step_document(args.part, qr=_options_qr(ns), profile=args.profile or DEFAULT_PROFILE)
        return doc, Path(args.part).resolve().parent
    if opts:
        raise QR3DError(args.part, None, f"--{opts[0].replace('_', '-')} applies to a bare STEP "
                        f"file; a part file says it in its own fields (qr, profile)")
    doc = load_json_file(args.part)
    base = Path.cwd() if args.part == "-" else Path(args.part).resolve().parent
    return doc, base


def run(args: argparse.Namespace) -> int:
    from ..atomic import check_outputs
    from ..batch.manifest import CSV, JSONL, Manifest, folder_is_usable
    from ..batch.payloads import read_rows, resolve_versions
    from ..batch.run import DaskEngine, InlineEngine, Options, run_batch
    from ..batch.work import part_with_payload, source_of
    from ..check.decode import detectors
    from ..partfile import part_from_dict
    from ..pipeline import check_start_gcode

    # ---- everything is checked before any work and before anything is written
    why = folder_is_usable(args.output)
    if why:
        raise QR3DError(args.output, None, why)
    rows, carried = read_rows(args.data, args.column)
    doc, base = _document(args, rows[0].payload)
    part = part_from_dict(doc, file=args.part, base_dir=base, sets=args.sets,
                          path=None if args.part == "-" else Path(args.part))
    for w in part.warnings:
        warn(w)
    if Path(args.output).is_dir():    # the manifest, rewritten as rows finish, is not read
        check_outputs([Path(args.output) / JSONL, Path(args.output) / CSV],
                      [(args.data, "the data file"), *part_inputs(part)])
    check_start_gcode(part.profile)
    if part.qr is None:
        raise QR3DError(args.part, "qr", "the part has no QR code: a batch needs one (its "
                        "surface, place and size; each row gives the data)")
    if part.qr.embedded is not None:
        raise QR3DError(args.part, "qr.embedded", "the part's code is grooved in already: a "
                        "batch grooves each payload into the part without a code")
    version = args.qr_version if args.qr_version is not None else part.qr.version
    rows = resolve_versions(args.data, rows, part.qr.ecc, version)
    part_with_payload(part, rows[0].payload, version)       # the variant builds
    if args.spacing is not None and not args.plate:
        raise QR3DError(None, None, "--spacing applies to --plate (the gap between the parts "
                        "on a plate)")
    plate = None
    if args.plate:
        from ..batch.plate import PlateOptions, check_room
        plate = PlateOptions(part.profile, 5.0 if args.spacing is None else args.spacing,
                             part.name)
        check_room(part)
    src = source_of(doc, file=args.part, base_dir=base, sets=args.sets, version=args.qr_version)
    opts = Options(until_readable=args.until_readable, require=args.require, png=args.png,
                   plate=plate)
    batch = hashlib.sha256(json.dumps([src.token, __version__, args.until_readable, args.require,
                                       None if plate is None else plate.spacing],
                                      sort_keys=True).encode()).hexdigest()[:16]

    folder = Path(args.output)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(folder, batch, carried, list(detectors()))
    for w in manifest.load():
        warn(w)
    versions = sorted({r.version for r in rows})
    progress(f"batch: {len(rows)} payloads from {args.data}, QR version "
             f"{'/'.join(map(str, versions))} at ECC {part.qr.ecc}, part {part.name}")

    def engine(todo: int):
        if args.scheduler:
            return DaskEngine(scheduler=args.scheduler)
        if args.workers == 0:
            return InlineEngine()
        return DaskEngine(workers=args.workers or max(1, min(os.cpu_count() or 1, todo)))

    s = run_batch(src, rows, manifest, folder, engine, opts, progress)
    mean = sum(s.per_code_s) / len(s.per_code_s) if s.per_code_s else None
    progress(f"batch: {s.ok + s.skipped} of {s.rows} codes done and read ({s.skipped} before this "
             f"run), {s.unreadable} unreadable, {s.failed} failed, in {s.seconds:.1f} s"
             + (f" ({mean:.1f} s per code on a worker)" if mean else "")
             + f"; manifest: {folder / 'manifest.csv'}")
    return 0 if s.unreadable == 0 and s.failed == 0 else EXIT_SOME_FAILED
