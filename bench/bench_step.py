"""STEP in, G-code out: read + embed + slice of STEP parts by qr3d, against
PrusaSlicer (Debian's 2.5, which imports STEP through Open CASCADE too)
slicing the same files at the same layer height, in the same run.

    .venv/bin/python bench/bench_step.py [--runs 2] [--only plate]

The parts are built in code (tests/lib/support/step_parts.py) and written as
STEP: a filleted plate with the code on its top face, and a revolved bottle
with the code on its cylindrical body.  Ours: read the STEP file, embed the
code (the paper's steps 1-5, the obscurance loop), put the grooved face back
into the B-rep, slice the B-rep (OCCT for the faces, qr3d's direct slicer
for the grooved face), toolpaths and G-code.  PrusaSlicer slices the
embedded STEP file (its grooves included) and, for scale, the plain one.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "lib"), str(ROOT / "bench")]

from bench_slice import prusa, prusa_version  # noqa: E402
from support import step_parts as sp  # noqa: E402

from qr3d_slice.commands.common import load_part  # noqa: E402
from qr3d_slice.partfile import part_outputs  # noqa: E402
from qr3d_slice.pipeline import embed_code, slice_part  # noqa: E402

CASES = {   # part, the code's centre, module size
    "plate": (sp.filleted_plate, (30.0, 20.0, 8.0), None),
    "bottle": (sp.bottle, (0.0, 15.0, 16.0), 0.6),
}


def _args(path: Path, at, module_mm) -> argparse.Namespace:
    return argparse.Namespace(part=str(path), sets=[], data="SN-0001", at=at, surface=None,
                         module_mm=module_mm, ecc=None, rotate_deg=None, ob_lim=None, profile=None)


def run_ours(src: Path, at, module_mm, out: Path) -> dict:
    s: dict[str, float] = {}
    t = time.perf_counter()
    part = load_part(_args(src, at, module_mm))
    s["read"] = time.perf_counter() - t
    t = time.perf_counter()
    emb = embed_code(part).part
    s["embed"] = time.perf_counter() - t
    res = slice_part(emb)
    s.update({k: v for k, v in res.seconds.items() if k != "embed"})
    for path, data in part_outputs(emb, str(out)):
        Path(path).write_bytes(data if isinstance(data, bytes) else data.encode())
    s["lines"] = res.gcode.count("\n")
    s["layers"] = res.stats.layer_count
    return s, emb, res


def bench(name: str, runs: int, tmp: Path) -> None:
    make, at, module_mm = CASES[name]
    src = sp.write(make(), tmp / f"{name}.step")
    print(f"\n== {name}: {src.stat().st_size / 1e3:.0f} kB STEP")
    best = None
    for _ in range(runs):
        s, emb, res = run_ours(src, at, module_mm, tmp / f"{name}.qr.step")
        total = sum(v for k, v in s.items() if k not in ("lines", "layers"))
        best = (total, s, emb, res) if best is None or total < best[0] else best
    total, s, emb, res = best
    print("  qr3d:   " + ", ".join(f"{k} {v:.2f} s" for k, v in s.items()
                                  if k not in ("lines", "layers"))
          + f"  | total {total:.2f} s ({s['layers']} layers, {s['lines']} lines; best of {runs})")
    if not shutil.which("prusa-slicer"):
        print("  PrusaSlicer: not installed (apt-get install prusa-slicer) - skipped")
        return
    for label, f in (("embedded STEP", tmp / f"{name}.qr.step"), ("plain STEP", src)):
        times, what = [], ""
        for _ in range(runs):
            dt, what = prusa(f, tmp / f"{name}.prusa.gcode", emb, res.placement)
            times.append(dt)
        print(f"  {prusa_version()} on the {label}: {min(times):.2f} s ({what})")
        if label == "embedded STEP" and not what.startswith("failed"):
            print(f"  ratio:  qr3d read+embed+slice {total:.2f} s / PrusaSlicer {min(times):.2f} s"
                  f" = {total / min(times):.2f}; slicing alone "
                  f"{(s['solid'] + s['slice'] + s['toolpaths'] + s['gcode']) / min(times):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--only", choices=sorted(CASES), default=None)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in ([a.only] if a.only else list(CASES)):
            bench(name, a.runs, Path(tmp))


if __name__ == "__main__":
    main()
