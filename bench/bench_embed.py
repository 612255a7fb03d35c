"""The paper's Table 1, reproduced on the examples (run by hand).

For each example, the global offsets are applied one by one and N_lim (the
share of offset points with W < Ob_lim) is recorded for every Ob_lim of the
paper's table at once (W after k global offsets does not depend on Ob_lim),
so one pass gives the offset count for each Ob_lim: the first k with
N_lim >= 50 %.  Printed beside the paper's figures for comparable models,
with the time of a full `embed` of each example (its own parameters) and
where the time goes.

    python bench/bench_embed.py [--d-max MM] [--max-offsets N]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import time
from pathlib import Path

import numpy as np

from qr3d_slice.embed.frame import build_frame
from qr3d_slice.embed.grid import CodeGrid
from qr3d_slice.embed.groove import D_MAX_MM, GrooveState
from qr3d_slice.embed.knots import code_knots
from qr3d_slice.embed.pipeline import code_centre, embed
from qr3d_slice.embed.refine import refine
from qr3d_slice.partfile import part_from_dict
from qr3d_slice.qrcode import qr_matrix

ROOT = Path(__file__).resolve().parent.parent
# The paper's Table 1: model -> [(Ob_lim, offsets, N_lim %)]
PAPER = {
    "FLANGE 37x37": [(0.20, 2, 53.4), (0.15, 4, 51.0)],
    "PERFUME 21x21": [(0.13, 4, 50.6)],
    "CHOCOLATE 25x25": [(0.13, 4, 50.1)],
    "TABLET 25x25": [(0.20, 2, 53.4), (0.18, 3, 57.0), (0.15, 4, 54.0)],
    "WAVE 33x33": [(0.14, 4, 51.9)],
}
COMPARABLE = {"wave": "WAVE 33x33", "tablet": "TABLET 25x25"}
LIMITS = (0.13, 0.14, 0.15, 0.18, 0.20)


def load(name):
    doc = json.loads((ROOT / "examples" / f"{name}.json").read_text())
    return part_from_dict(doc, file=f"{name}.json", base_dir=ROOT / "examples")


def offsets_table(name, d_max, max_offsets):
    part = load(name)
    q, surf = part.qr, part.surfaces[part.qr.surface]
    grid = CodeGrid(qr_matrix(q.data, q.ecc, q.version), q.module_size(part.profile)[0])
    uv0 = code_centre(surf, part)
    frame = build_frame(surf, uv0, grid.size_mm, q.rotate_deg)
    ck = code_knots(surf, frame, grid, uv0, name=q.surface)
    st = GrooveState(surf, frame, grid, ck, refine(surf, frame, ck), d_max=d_max)
    rows = []
    for k in range(1, max_offsets + 1):
        st.deepen()
        w = st.obscurance()
        rows.append([100.0 * (w < lim).mean() for lim in LIMITS])
    return grid.n, np.array(rows)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--d-max", type=float, default=D_MAX_MM)
    ap.add_argument("--max-offsets", type=int, default=6)
    args = ap.parse_args()
    print(f"d_max = {args.d_max:g} mm; N_lim % after each global offset, per Ob_lim")
    for name in ("wave", "tablet"):
        n, rows = offsets_table(name, args.d_max, args.max_offsets)
        print(f"\n{name} ({n}x{n}):  offsets  " + "  ".join(f"Ob_lim {l:.2f}" for l in LIMITS))
        for k, r in enumerate(rows, 1):
            print(f"{'':14}{k:7d}  " + "  ".join(f"{x:11.1f}" for x in r))
        paper = PAPER[COMPARABLE[name]]
        for lim, off, pct in paper:
            i = LIMITS.index(lim)
            hit = np.flatnonzero(rows[:, i] >= 50.0)
            ours = f"{hit[0] + 1} ({rows[hit[0], i]:.1f} %)" if hit.size else f"> {len(rows)}"
            print(f"  Ob_lim {lim:.2f}: paper {COMPARABLE[name]} {off} offsets ({pct} %), qr3d {ours}")
    print("\nfull embed of each example with its own parameters:")
    for name in ("wave", "tablet", "puck"):
        part = load(name)
        prof = cProfile.Profile()
        t = time.perf_counter()
        try:
            prof.enable()
            emb = embed(part)
            prof.disable()
            took = time.perf_counter() - t
            gr = emb.grooves
            print(f"  {name}: {took:.2f} s, {gr.global_offsets} global + {gr.local_offsets} local "
                  f"offsets, N_lim {gr.n_lim_global:.1f} %, {len(gr.w)} offset points")
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(
                r"embed/(groove|refine|knots|frame|obscurance|trace_numba)\.py|projection\.py")
            for line in s.getvalue().splitlines():
                if "(" in line and "/" in line and float(line.split()[3]) > 0.05 * took:
                    print("      " + line.strip())
        except Exception as err:  # report and go on: the bench is a measurement
            prof.disable()
            print(f"  {name}: failed after {time.perf_counter() - t:.2f} s: {err}")


if __name__ == "__main__":
    main()
