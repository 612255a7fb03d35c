"""A G-code file summed up layer by layer, for golden tests: what a change
of the code's structure must not change (the header, and per layer its z,
moves, filament, path length and retractions).

Floats are compared to a relative 1e-9 (the file prints 3-5 decimals, so
only a real change moves them); counts exactly.  `python -m
support.gcode_summary FILE.gcode > tests/golden/NAME.json` (run from
tests/lib) writes one.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections import defaultdict

from .gcode_parser import parse_gcode

REL = 1e-9


def summary(text: str) -> dict:
    prog = parse_gcode(text)
    per = defaultdict(lambda: {"segments": 0, "e_mm": 0.0, "length_mm": 0.0,
                               "travels": 0, "retractions": 0})
    for s in prog.segments:
        d = per[s.layer]
        d["segments"] += 1
        d["e_mm"] += s.e
        d["length_mm"] += s.length
    for t in prog.travels:
        per[t.layer]["travels"] += 1
    for m in prog.e_moves:
        if m.e < 0:
            per[m.layer]["retractions"] += 1
    z = prog.layer_z()
    layers = [{"layer": n, "z": z.get(n), **{k: (round(v, 6) if isinstance(v, float) else v)
                                              for k, v in per[n].items()}}
              for n in prog.layers]
    return {"sha256": hashlib.sha256(text.encode()).hexdigest(),
            "lines": text.count("\n"),
            "header": dict(prog.header),
            "layers": layers}


def differences(got: dict, want: dict) -> list[str]:
    """What differs between two summaries (the sha256 aside), in words."""
    out = []
    for k in ("lines", "header"):
        if got[k] != want[k]:
            out.append(f"{k}: {got[k]!r} != {want[k]!r}")
    if len(got["layers"]) != len(want["layers"]):
        out.append(f"{len(got['layers'])} layers, golden {len(want['layers'])}")
    for a, b in zip(got["layers"], want["layers"]):
        for key, va in a.items():
            vb = b.get(key)
            same = (math.isclose(va, vb, rel_tol=REL, abs_tol=1e-6)
                    if isinstance(va, float) and isinstance(vb, float) else va == vb)
            if not same:
                out.append(f"layer {a['layer']}: {key} {va!r} != {vb!r}")
    return out


if __name__ == "__main__":
    with open(sys.argv[1], encoding="utf-8") as f:
        json.dump(summary(f.read()), sys.stdout, indent=1)
    sys.stdout.write("\n")
