"""`qr3d embed part.json -o part.embedded.json [--report R] [--png PREFIX] [--stl S]`."""

from __future__ import annotations

import argparse
import json
import sys

from ..atomic import atomic_write
from ..cli import add_part_arguments, load_part, warn
from ..jsonio import dumps_pretty


def embed_cmd_args(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    p.add_argument("-o", "--output", required=True, help="the embedded part file ('-' for stdout)")
    p.add_argument("--report", help="write the run's Table 1 and W per offset point as JSON")
    p.add_argument("--png", metavar="PREFIX",
                   help="write PREFIX-obscurance.png (Fig. 10) and PREFIX-shaded.png")
    p.add_argument("--stl", help="also export the embedded solid as STL")
    from ..commands import add_until_readable
    add_until_readable(p)


def embed_cmd(args: argparse.Namespace) -> int:
    from ..pipeline import embed_code
    from .report import obscurance_png, report_dict, shaded_png, table1

    part = load_part(args)
    progress = lambda s: print(f"qr3d: {s}", file=sys.stderr)
    emb = embed_code(part, progress, until_readable=args.until_readable)
    for w in emb.warnings:
        warn(w)
    rep = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name)
    # Everything is computed before anything is written: a failed run leaves no file.
    outputs = [(args.output, dumps_pretty(emb.document))]
    if args.report:
        outputs.append((args.report, json.dumps(rep, indent=1) + "\n"))
    if args.png:
        outputs.append((f"{args.png}-obscurance.png", obscurance_png(emb, part.qr.ob_lim)))
        outputs.append((f"{args.png}-shaded.png", shaded_png(emb)))
    if args.stl:
        from ..part import part_from_dict
        from ..solid import solid_of_part
        from ..export import solid_bytes
        embedded = part_from_dict(emb.document, file=args.output, base_dir=part.path.parent
                                  if part.path else None, geometry=False)
        outputs.append((args.stl, solid_bytes(solid_of_part(embedded), "stl")))
    for path, data in outputs:
        atomic_write(path, data)
    print(table1(rep), file=sys.stdout if args.output != "-" else sys.stderr)
    return 0
