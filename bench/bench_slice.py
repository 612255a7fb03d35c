"""qr3d slice against CuraEngine (and PrusaSlicer) on the examples, in the
same run, several times each; prints the stage times and the ratios.

    .venv/bin/python bench/bench_slice.py [--runs 3] [--only puck] [--stl-tol 0.05] [--prusa]

Ours: the whole process, part file to G-code -- embed, solid (validation
mesh), direct slicing of the B-spline surfaces (contours within the
profile's 1 um chord tolerance), toolpaths, G-code -- in this process, the
best of --runs.  CuraEngine 4.13 (Debian's ``cura-engine``; the printer
definitions from Debian's ``cura`` package, found in CURA_DEFINITIONS or
/tmp/cura/x/usr/share/cura/resources) and PrusaSlicer 2.5 (``--prusa``,
Debian's ``prusa-slicer``) slice the embedded part's STL tessellated to
--stl-tol (0.05 mm: the issue's), at the same layer height, 2 walls, 20 %
infill; the export is not counted for them.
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

CASES = {"wave": {}, "puck": {}, "tablet": {"ob_lim": 0.2}}   # the tablet embeds within its thickness at 0.20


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


def cura_definitions() -> Path | None:
    import os
    for d in (os.environ.get("CURA_DEFINITIONS"), "/usr/share/cura/resources",
              "/tmp/cura/x/usr/share/cura/resources"):
        if d and (Path(d) / "definitions" / "fdmprinter.def.json").is_file():
            return Path(d)
    return None


def cura(stl: Path, out: Path, part) -> tuple[float, str]:
    import os
    res = cura_definitions()
    proc, pr = part.profile.process, part.profile.printer
    env = dict(os.environ, CURA_ENGINE_SEARCH_PATH=f"{res}/definitions:{res}/extruders")
    sets = {"layer_height": proc.layer_height_mm, "layer_height_0": proc.first_layer_height_mm,
            "wall_line_count": 2, "top_layers": 4, "bottom_layers": 4,
            "infill_sparse_density": 20, "material_diameter": pr.filament_mm,
            "machine_width": pr.bed_x_mm, "machine_depth": pr.bed_y_mm,
            "machine_height": pr.height_mm, "center_object": "true",
            "machine_gcode_flavor": "RepRap (Marlin/Sprinter)"}
    cmd = ["CuraEngine", "slice", "-j", str(res / "definitions" / "fdmprinter.def.json")]
    for k, v in sets.items():
        cmd += ["-s", f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"]
    cmd += ["-e0", "-l", str(stl), "-o", str(out)]
    t = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t
    if run.returncode != 0 or not out.is_file():
        return dt, "failed: " + (run.stderr or run.stdout).strip().splitlines()[-1][:200]
    return dt, f"{sum(1 for _ in out.open())} lines"


def ours(name: str, layer: float | None):
    """One whole run, part file to G-code: (stage seconds, result)."""
    part = load(name, layer)
    t = time.perf_counter()
    emb = embedded(part)
    t_embed = time.perf_counter() - t
    res = slice_part(emb)
    s = dict(res.seconds)
    s["embed"] = t_embed
    return s, res


def bench(name: str, layer: float | None, stl_tol: float, runs: int, with_prusa: bool,
          tmp: Path, serial: bool = False) -> None:
    part = load(name, layer)
    proc = part.profile.process
    print(f"\n== {name}: {proc.layer_height_mm:g} mm layers, chord tolerance "
          f"{proc.chord_tol_mm * 1000:g} um; {runs} run(s) each, best taken")
    from qr3d_slice.export import export_solid
    from qr3d_slice.solid import build_solid
    emb = embedded(part)
    t = time.perf_counter()
    solid = build_solid(emb.solid_spec(), stl_tol)
    stl = tmp / f"{name}.stl"
    export_solid(solid, stl)
    print(f"  STL:    {len(solid.mesh.faces)} triangles at {stl_tol * 1000:g} um, "
          f"{stl.stat().st_size / 1e6:.1f} MB (written in {time.perf_counter() - t:.2f} s; "
          f"not counted)")
    peers = []
    if shutil.which("CuraEngine") and cura_definitions():
        peers.append(("CuraEngine 4.13", lambda: cura(stl, tmp / f"{name}.cura.gcode", emb)))
    else:
        print("  CuraEngine: not installed (apt-get install cura-engine; definitions from the "
              "cura package) - skipped")
    if with_prusa and shutil.which("prusa-slicer"):
        peers.append((prusa_version(), lambda: prusa(stl, tmp / f"{name}.prusa.gcode", emb, None)))
    best: dict = {}
    from qr3d_slice import parallel
    for _ in range(runs):               # interleaved: the machine's load hits all alike
        s, res = ours(name, layer)
        total = sum(s.values())
        if "ours" not in best or total < best["ours"][0]:
            best["ours"] = (total, s, res)
        if serial:                      # the same in one process: what the pool gains
            parallel.set_jobs(1)
            s1, _ = ours(name, layer)
            parallel.set_jobs(None)
            if "serial" not in best or sum(s1.values()) < best["serial"][0]:
                best["serial"] = (sum(s1.values()), s1)
        for label, run in peers:
            dt, what = run()
            if label not in best or dt < best[label][0]:
                best[label] = (dt, what)
    total, s, res = best["ours"]
    print(f"  qr3d ({parallel.workers()} processes): " + ", ".join(f"{k} {v:.2f} s" for k, v in s.items())
          + f"  | whole process {total:.2f} s")
    if serial:
        t1, s1 = best["serial"]
        print("  qr3d (1 process): " + ", ".join(f"{k} {v:.2f} s" for k, v in s1.items())
              + f"  | whole process {t1:.2f} s; the pool gains x{t1 / total:.2f}")
    roads = read_roads(res.gcode)
    print(f"  G-code: {res.gcode.count(chr(10))} lines, {res.stats.layer_count} layers, "
          f"{len(roads)} roads, ~{res.stats.time_s / 60:.0f} min, {res.stats.filament_g:.1f} g")
    print("  quality: " + quality(res.gcode, roads))
    for label, _ in peers:
        dt, what = best[label]
        print(f"  {label}: {dt:.2f} s ({what}); ratio qr3d / it = {total / dt:.2f}")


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
    ap.add_argument("--stl-tol", type=float, default=0.05, help="the peers' STL chord tolerance, mm")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--prusa", action="store_true", help="also PrusaSlicer (slow on the grooves)")
    ap.add_argument("--only", choices=sorted(CASES), default=None)
    ap.add_argument("--serial", action="store_true", help="also ours in one process (the pool's gain)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in ([args.only] if args.only else ["wave", "puck"]):
            bench(name, args.layer, args.stl_tol, args.runs, args.prusa, Path(tmp), args.serial)


if __name__ == "__main__":
    main()
