"""part.json -> G-code for the wave and the tablet, stage by stage, and (where
Debian's ``prusa-slicer`` is installed) the same part exported as STL and
sliced by PrusaSlicer at the same layer height, in the same run.

    /work/venv/bin/python bench/bench_slice.py [--layer 0.14] [--stl-tol 0.01] [--only wave]

Ours: embed -> solid (validation mesh) -> direct slicing of the B-spline
surfaces (contours to the profile's chord tolerance) -> toolpaths + G-code.
PrusaSlicer: the embedded part's solid tessellated to ``--stl-tol`` (the
``qr3d export`` default, 0.01 mm), written as STL, sliced from that mesh.
The ratio compares slicing proper (ours: solid + slice + toolpaths+gcode;
theirs: prusa-slicer's wall time) -- the embedding is common to both.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qr3d_slice.partfile import part_from_dict  # noqa: E402
from qr3d_slice.pipeline import embedded, slice_part  # noqa: E402
from qr3d_slice.roads import read_roads  # noqa: E402

CASES = {"wave": {}, "tablet": {"ob_lim": 0.2}}   # the tablet embeds within its thickness at 0.20


def load(name: str, layer: float | None):
    path = ROOT / "examples" / f"{name}.json"
    doc = json.loads(path.read_text())
    doc["qr"].update(CASES[name])
    sets = [f"process.layer_height_mm={layer}"] if layer else None
    return part_from_dict(doc, file=str(path), base_dir=path.parent, path=path, sets=sets)


def prusa(stl: Path, out: Path, part, placement) -> tuple[float, str]:
    proc, pr = part.profile.process, part.profile.printer
    cmd = ["prusa-slicer", "--export-gcode", "--loglevel", "1",
           "--layer-height", f"{proc.layer_height_mm:g}",
           "--first-layer-height", f"{proc.first_layer_height_mm:g}",
           "--nozzle-diameter", "0.4", "--filament-diameter", f"{pr.filament_mm:g}",
           "--bed-shape", f"0x0,{pr.bed_x_mm:g}x0,{pr.bed_x_mm:g}x{pr.bed_y_mm:g},0x{pr.bed_y_mm:g}",
           "--max-print-height", f"{pr.height_mm:g}",
           "--center", f"{pr.bed_x_mm / 2:g},{pr.bed_y_mm / 2:g}",
           "--perimeters", "2", "--top-solid-layers", "4", "--fill-density", "20%",
           "--raft-layers", str(proc.raft_layers if proc.raft else 0),
           "--gcode-flavor", "marlin2", "-o", str(out), str(stl)]
    t = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if run.returncode != 0:
        return dt, "failed: " + (run.stderr or run.stdout).strip().splitlines()[-1][:200]
    return dt, f"{sum(1 for _ in out.open())} lines"


def prusa_version() -> str:
    out = subprocess.run(["prusa-slicer", "--help"], capture_output=True, text=True)
    for ln in (out.stdout + out.stderr).splitlines():
        if ln.startswith("PrusaSlicer"):
            return ln.split()[0]
    return "PrusaSlicer"


def bench(name: str, layer: float | None, stl_tol: float, tmp: Path) -> None:
    part = load(name, layer)
    proc = part.profile.process
    print(f"\n== {name}: {proc.layer_height_mm:g} mm layers, chord tolerance "
          f"{proc.chord_tol_mm * 1000:g} um")
    t = time.perf_counter()
    emb = embedded(part)
    t_embed = time.perf_counter() - t
    res = slice_part(emb)
    s = dict(res.seconds)
    s["embed"] = t_embed
    ours = s["solid"] + s["slice"] + s["toolpaths+gcode"]
    print("  ours:   " + ", ".join(f"{k} {v:.2f} s" for k, v in s.items())
          + f"  | slicing {ours:.2f} s, total {sum(s.values()):.2f} s")
    t = time.perf_counter()
    roads = read_roads(res.gcode)
    t_read = time.perf_counter() - t
    n_lines = res.gcode.count("\n")
    print(f"  G-code: {n_lines} lines, {res.stats.layer_count} layers, {len(roads)} roads "
          f"(read back in {t_read:.2f} s), ~{res.stats.time_s / 60:.0f} min, "
          f"{res.stats.filament_g:.1f} g")
    print("  quality: " + quality(res.gcode, roads))

    if not shutil.which("prusa-slicer"):
        print("  PrusaSlicer: not installed (apt-get install prusa-slicer) - skipped")
        return
    from qr3d_slice.export import export_solid
    from qr3d_slice.solid import build_solid
    t = time.perf_counter()
    solid = build_solid(emb.solid_spec(), stl_tol)
    stl = tmp / f"{name}.stl"
    export_solid(solid, stl)
    t_stl = time.perf_counter() - t
    print(f"  STL:    {len(solid.mesh.faces)} triangles at {stl_tol * 1000:g} um chord tolerance, "
          f"{stl.stat().st_size / 1e6:.1f} MB, tessellated + written in {t_stl:.2f} s")
    t_ps, what = prusa(stl, tmp / f"{name}.prusa.gcode", emb, res.placement)
    print(f"  {prusa_version()}: {t_ps:.2f} s ({what})")
    print(f"  ratio:  ours {ours:.2f} s / PrusaSlicer {t_ps:.2f} s = {ours / t_ps:.2f} "
          f"(with the STL export on their side: {ours / (t_ps + t_stl):.2f})")
    print(f"  contour accuracy: ours {proc.chord_tol_mm * 1000:g} um from the surfaces; "
          f"the STL's {stl_tol * 1000:g} um chord tolerance "
          f"({stl_tol / proc.chord_tol_mm:.0f}x coarser) before PrusaSlicer slices it")


def quality(text: str, roads) -> str:
    """What issue 16 measures: size, short extrusion segments, largest |E|,
    retractions (E-only moves backwards)."""
    import re

    import numpy as np
    code = re.sub(r";[^\n]*", "", text)
    e = np.array([float(v) for v in re.findall(r"\bE(-?\d+\.?\d*)", code)] or [0.0])
    pulls = len(re.findall(r"^G1 (?:F\S+ )?E-?\d", code, re.M))
    short = float((roads.length < 0.1).mean()) if len(roads) else 0.0
    return (f"{len(text.encode()) / 1e6:.1f} MB, {100 * short:.1f} % of extrusions < 0.1 mm, "
            f"max |E| {np.abs(e).max():.1f} mm, {pulls // 2} retractions")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layer", type=float, default=None, help="layer height (profile's if unset)")
    ap.add_argument("--stl-tol", type=float, default=0.01, help="STL chord tolerance, mm")
    ap.add_argument("--only", choices=sorted(CASES), default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in ([args.only] if args.only else list(CASES)):
            bench(name, args.layer, args.stl_tol, Path(tmp))


if __name__ == "__main__":
    main()
