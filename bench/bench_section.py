"""Timing of direct slicing: the wave (80 mm square, 0.14 mm layers) without
and with a QR-like grooved middle patch (41 x 41 modules on a 1:4:4:1 knot
grid: ~170 x 170 knot spans), and the tessellated solid for comparison.

    /work/venv/bin/python bench/bench_section.py [--modules 41]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "lib"))      # the tests' support package

from support.solids import example_spec, wave_five_patches  # noqa: E402

from qr3d_slice.slicer.section import Slicer  # noqa: E402
from qr3d_slice.model import SolidSpec  # noqa: E402
from qr3d_slice.solid import build_solid  # noqa: E402


def run(name: str, spec: SolidSpec, layer: float = 0.14, mesh_tol: float | None = 0.01) -> None:
    t0 = time.perf_counter()
    sl = Slicer(spec)
    t1 = time.perf_counter()
    zs = np.arange(0.5 * layer, sl.zmax, layer)
    polys = sl.sections(zs)
    t2 = time.perf_counter()
    nv = sum(len(g.exterior.coords) + sum(len(i.coords) for i in g.interiors)
             for p in polys for g in p.geoms)
    holes = max(sum(len(g.interiors) for g in p.geoms) for p in polys)
    grid = sum(len(g.us) * len(g.vs) for g in sl.grids)
    print(f"{name}: {len(zs)} layers, grid {grid} nodes: setup {t1 - t0:.2f} s,"
          f" slicing {t2 - t1:.2f} s ({1e3 * (t2 - t1) / len(zs):.1f} ms/layer),"
          f" {nv} vertices, up to {holes} holes per layer")
    if mesh_tol:
        t3 = time.perf_counter()
        so = build_solid(spec, mesh_tol)
        t4 = time.perf_counter()
        print(f"  solid at tol {mesh_tol} mm: {len(so.mesh.faces)} triangles in {t4 - t3:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--modules", type=int, default=41)
    a = ap.parse_args()
    run("wave", example_spec("wave"))
    run("tablet", example_spec("tablet"))
    run("puck", example_spec("puck"))
    run(f"wave + {a.modules}x{a.modules} grooved modules",
        SolidSpec.slab(wave_five_patches(True, a.modules), 0.0))
    try:                                   # the real thing, if the embedding runs here
        from qr3d_slice.embed.pipeline import embed
        from qr3d_slice.partfile import read_part
        part = read_part(ROOT / "examples" / "wave.json")
        t = time.perf_counter()
        emb = embed(part, progress=lambda s: None).part
        print(f"(embedded the wave's QR code in {time.perf_counter() - t:.1f} s)")
        run("wave with its embedded QR code", emb.solid_spec())
    except Exception as exc:  # the embedding is another module's work
        print(f"(embedded wave skipped: {exc})")


if __name__ == "__main__":
    main()
