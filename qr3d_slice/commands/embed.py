"""`qr3d embed part.json -o part.embedded.json [--report R] [--png PREFIX] [--stl S]`."""

from __future__ import annotations

import argparse
import json
import sys

from ..atomic import check_outputs, write_outputs
from ..errors import QR3DError
from .common import add_part_arguments, add_until_readable, load_part, part_inputs, progress, warn


def arguments(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    p.add_argument("-o", "--output", required=True,
                   help="the embedded part file ('-' for stdout); for a STEP part X.step (the "
                        "embedded solid, its code recorded in the header) or X.json (with X.step "
                        "written beside it)")
    p.add_argument("--report", help="write the run's Table 1 and W per offset point as JSON")
    p.add_argument("--png", metavar="PREFIX",
                   help="write PREFIX-obscurance.png (Fig. 10) and PREFIX-shaded.png")
    p.add_argument("--stl", help="also export the embedded solid as STL")
    add_until_readable(p)


def run(args: argparse.Namespace) -> int:
    from ..embed.report import obscurance_png, report_dict, shaded_png, table1
    from ..partfile import part_outputs, step_beside
    from ..pipeline import embed_code

    pngs = [f"{args.png}-obscurance.png", f"{args.png}-shaded.png"] if args.png else []
    part = load_part(args, outputs=[args.output, args.report, args.stl, *pngs])
    beside = step_beside(args.output) if part.is_step and args.output != "-" else None
    if beside:
        try:
            check_outputs([args.output, beside], part_inputs(part))
        except QR3DError as e:        # say why a file that was not named is written
            raise QR3DError(beside, None, f"{args.output}'s embedded solid goes here, but "
                            f"this file {e.message}") from None
    emb = embed_code(part, progress, until_readable=args.until_readable)
    for w in emb.warnings:
        warn(w)
    rep = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name)
    # Everything is computed before anything is written: a failed run leaves no file.
    outputs = part_outputs(emb.part, args.output)
    if args.report:
        outputs.append((args.report, json.dumps(rep, indent=1) + "\n"))
    if args.png:
        outputs.append((f"{args.png}-obscurance.png", obscurance_png(emb, part.qr.ob_lim)))
        outputs.append((f"{args.png}-shaded.png", shaded_png(emb)))
    if args.stl:
        from ..export import solid_bytes
        from ..pipeline import checked_solid
        from ..solid import DEFAULT_TOL_MM
        outputs.append((args.stl, solid_bytes(checked_solid(emb.part, DEFAULT_TOL_MM), "stl")))
    write_outputs(outputs)                    # all or none
    print(table1(rep), file=sys.stdout if args.output != "-" else sys.stderr)
    return 0
