"""`qr3d validate part.json`: check a part file and print what it holds."""

from __future__ import annotations

import argparse

import numpy as np

from .. import qrcode
from ..model import CompositeSurface, Slab, surface_patches
from ..partfile import embedded_to_dict
from .common import add_part_arguments, load_part, warn


def arguments(p: argparse.ArgumentParser) -> None:
    add_part_arguments(p)


def run(args: argparse.Namespace) -> int:
    part = load_part(args)
    prof = part.profile
    out = [f"part: {part.name} ({args.part})",
           f"profile: {prof.name} from {prof.origin}" + (" with overrides" if part.overrides else "")
           + (f" and {len(args.sets)} --set" if args.sets else "")]
    if part.surfaces:                     # a STEP part without a code has none of its own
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
    if part.is_step:
        from ..brep import bounds
        st = part.solid
        unit = "" if st.brep.unit_mm == 1.0 else f", converted from {st.brep.unit} (x {st.brep.unit_mm:g})"
        out.append(f"solid: STEP {st.file}: one closed solid of {len(st.brep.faces)} "
                   f"face{'' if len(st.brep.faces) == 1 else 's'}{unit}"
                   + ("" if st.grooved is None else f"; face:{st.grooved} carries the grooves"))
        lo, hi = bounds(st.brep)
        what = "bounding box"
    else:
        if isinstance(part.solid, Slab):
            out.append(f"solid: slab under surface {part.solid.surface!r} down to base_z ="
                       f" {part.solid.base_z:g} mm")
        else:
            out.append(f"solid: closed shell of {len(part.surfaces)} surface(s)")
        pts = np.concatenate([p.control_points.reshape(-1, 3)
                              for s in part.surfaces.values() for p in surface_patches(s)])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        what = "bounding box of control points"
    out.append(f"{what}: " + ", ".join(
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
            rec = embedded_to_dict(q.embedded)
            out.append(f"  embedded: {', '.join(f'{k}={v}' for k, v in list(rec.items())[:8])}")
    out.append("ok")
    print("\n".join(out))
    for w in warnings:
        warn(w)
    return 0


def _describe_patch(p) -> str:
    (u0, u1), (v0, v1) = p.domain
    return (f"degree ({p.degree[0]}, {p.degree[1]}), {p.shape[0]} x {p.shape[1]} control points,"
            f" {'rational' if p.rational else 'not rational'}, u in [{u0:g}, {u1:g}],"
            f" v in [{v0:g}, {v1:g}]")
