"""`qr3d check part.json [--png view.png] [--from-gcode part.gcode] [--tilt DEG]
[--material COLOUR] [--sweep-tilt] [--require any|all]`.

Renders the code as a camera above it sees it (check.camera), decodes it with
OpenCV's detectors (check.decode), prints per detector what it read, the
contrast figures and the paper's Table 1 figures, and exits 0 only when the
expected data is read (by at least one detector; --require all: by every
available detector), 3 when it is not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
import time

from ..atomic import atomic_write
from ..errors import QR3DError
from .common import add_part_arguments, finite_float, load_part, read_text, warn

EXIT_UNREADABLE = 3


def arguments(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)
    p.add_argument("--png", help="write the camera's picture (RGB PNG)")
    p.add_argument("--from-gcode", metavar="GCODE",
                   help="render the printed geometry of this G-code (from `qr3d slice` of the "
                        "part) instead of the ideal surface")
    p.add_argument("--tilt", type=finite_float("an angle in degrees", 90.0), default=0.0,
                   metavar="DEG",
                   help="view direction tilted from k by DEG about the code's x axis (default 0)")
    p.add_argument("--material", metavar="COLOUR",
                   help="material colour: white (default), natural, grey, yellow, orange, red, "
                        "green, blue, black or #rrggbb")
    p.add_argument("--sweep-tilt", action="store_true",
                   help="also find the largest tilt (0..40 deg by 2.5) at which every detector "
                        "still reads the code")
    p.add_argument("--require", choices=("any", "all"), default="any",
                   help="exit 0 when any (default) / all available detectors read the data")
    p.add_argument("--seed", type=int, default=0, help="camera noise seed (default 0)")


def read_gcode_roads(path: str):
    from ..roads import read_roads
    text = read_text(path, "G-code")
    try:
        return read_roads(text)
    except QR3DError as e:
        raise e.located(path) from None
    except ValueError as e:
        raise QR3DError(path, None, f"cannot read the G-code's roads: {e}") from None


def run(args: argparse.Namespace) -> int:
    from ..check.camera import material_rgb, png_bytes
    from ..check.decode import check_scene, detectors, sweep_tilt, wechat_uses_models
    from ..check.embedded import scene_from_embedding, scene_of_embedded
    from ..check.scene import scene_from_gcode
    from ..embed.report import report_dict, table1
    from ..pipeline import embed_code

    material_rgb(args.material)              # bad colours fail before any work
    part = load_part(args, outputs=[args.png],
                     inputs=[(args.from_gcode, "the G-code")] if args.from_gcode else [])
    if part.qr is None:
        raise QR3DError(args.part, "qr", "the part has no QR code to check")
    t0 = time.perf_counter()
    say = lambda s: print(f"qr3d: check: {s}", file=sys.stderr)
    try:
        if part.qr.embedded is None:         # embedded in memory first
            emb = embed_code(part, say)
            rep = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name, points=False)
            scene = scene_from_embedding(emb, part.qr.data, name=part.name, report=rep)
        else:
            emb, scene = None, scene_of_embedded(part)
    except QR3DError as e:
        raise e.located(args.part) from None
    t_scene = time.perf_counter() - t0
    if emb is not None:
        for w in emb.warnings:
            warn(w)
    t_gcode = None
    if args.from_gcode:
        tg = time.perf_counter()
        roads = read_gcode_roads(args.from_gcode)
        try:
            scene = scene_from_gcode(scene, roads)
        except QR3DError as e:
            raise e.located(args.from_gcode) from None
        t_gcode = time.perf_counter() - tg
    t1 = time.perf_counter()
    kw = dict(material=args.material, seed=args.seed)
    res = check_scene(scene, require=args.require, tilt_deg=args.tilt, **kw)
    t_check = time.perf_counter() - t1
    r, st = res.rendering, res.stats
    out = []
    src = f"the G-code {args.from_gcode}" if args.from_gcode else "the surface"
    out.append(f"check: {part.name} ({args.part}), {scene.grid.n}x{scene.grid.n} modules of "
               f"{scene.grid.module_mm:g} mm, rendered from {src}")
    how = (f"embedded in memory in {emb.seconds:.2f} s" if emb is not None
           else "embedded part file")
    t_field = t_scene - (emb.seconds if emb is not None else 0.0)
    out.append(f"  geometry: {how}; surface height field {scene.field.shape[0]}x"
               f"{scene.field.shape[1]} in {t_field:.2f} s"
               + ("" if t_gcode is None else f"; G-code read and rasterised in {t_gcode:.2f} s"))
    out.append(f"  view: tilt {args.tilt:g} deg about x, material {args.material or 'white'}, "
               f"{r.gray.shape[1]}x{r.gray.shape[0]} px; render + decode {t_check:.2f} s")
    out.append(f"  contrast: {st['contrast']:+.3f} (darkest light module {st['light_min']:.3f}, "
               f"brightest dark module {st['dark_max']:.3f}; mean light {st['light_mean']:.3f}, "
               f"dark {st['dark_mean']:.3f}; {st['misread_modules']} module(s) on the wrong side "
               f"of the mid threshold)")
    names = list(detectors())
    note = ("" if "WeChatQRCode" not in names else
            " (WeChat: CNN models)" if wechat_uses_models() else
            " (WeChat: no model files, traditional detector)")
    out.append(f"detectors{note}:")
    for d in res.results:
        out.append("  " + d.line())
    if scene.report is not None:
        out.append("Table 1:")
        out.extend("  " + ln for ln in table1(scene.report).splitlines())
    sweep = None
    if args.sweep_tilt:
        t2 = time.perf_counter()
        sweep = sweep_tilt(scene, **kw)
        a = lambda v: "none (not even head-on)" if v is None else f"{v:g} deg"
        out.append(f"tilt sweep (0..{sweep['max']:g} by {sweep['step']:g} deg, "
                   f"{time.perf_counter() - t2:.1f} s):")
        out.append(f"  every detector reads up to: {a(sweep['all'])}")
        out.append(f"  at least one reads up to: {a(sweep['any'])}")
        for n, v in sweep["per_detector"].items():
            out.append(f"  {n}: up to {a(v)}")
    who = "every available detector" if args.require == "all" else "at least one detector"
    out.append(f"readable: {'yes' if res.readable else 'NO'} ({who} must read the data)")
    if args.png:
        atomic_write(args.png, png_bytes(r))
    print("\n".join(out))
    return 0 if res.readable else EXIT_UNREADABLE
