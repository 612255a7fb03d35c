"""Benchmark of the B-spline core against scipy's NdBSpline, same run.

* evaluation of 1,000,000 points with first derivatives on the wave example
  (points/s, ours and NdBSpline's for the point and both partials, and the
  numpy basis functions with a gather, the compiled kernel's twin);
* knot insertion of a 37x37 code's grid (4 knots per module plus buffer and
  transient zones: ~160 per direction) into the wave surface, against
  inserting the same knots one by one with scipy's BSpline.insert_knot.

Run by hand: python bench/bench_bspline.py
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import BSpline, NdBSpline

from qr3d_slice.bspline import BSplineSurface, local_basis

ROOT = Path(__file__).resolve().parent.parent


def best(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> None:
    doc = json.loads((ROOT / "examples" / "wave.json").read_text())
    surf = BSplineSurface.from_dict(doc["surfaces"]["top"])
    rng = np.random.default_rng(0)
    n = 1_000_000
    u, v = rng.random(n), rng.random(n)

    t_ours, d = best(lambda: surf.derivatives(u, v, order=1))
    nd = NdBSpline((surf.knots_u, surf.knots_v), surf.control_points, surf.degree)
    xi = np.column_stack([u, v])
    t_ref, ref = best(lambda: (nd(xi), nd(xi, nu=(1, 0)), nd(xi, nu=(0, 1))))
    err = max(np.abs(d[:, 0, 0] - ref[0]).max(), np.abs(d[:, 1, 0] - ref[1]).max(),
              np.abs(d[:, 0, 1] - ref[2]).max())
    print(f"evaluate 1e6 points + r_u + r_v: qr3d {t_ours:.3f} s ({n / t_ours / 1e6:.2f} M pts/s), "
          f"NdBSpline {t_ref:.3f} s ({n / t_ref / 1e6:.2f} M pts/s); ratio {t_ref / t_ours:.2f}x; "
          f"max diff {err:.1e} mm")

    def numpy_twin():
        out = []
        for s in range(0, n, 1 << 15):      # blocks bound the (N, 4, 4, 4) gather
            uu, vv = u[s:s + (1 << 15)], v[s:s + (1 << 15)]
            bu, bv, iu, iv = local_basis(surf, uu, vv, 1)
            local = surf.homogeneous[iu[:, :, None], iv[:, None, :]]
            out.append(np.einsum("nka,nabd,nlb->nkld", bu, local, bv, optimize=True))
        return np.concatenate(out)

    t_np, d_np = best(numpy_twin)
    print(f"  numpy basis functions + gather (the kernel's twin): {t_np:.3f} s; "
          f"kernel {t_np / t_ours:.1f}x faster; max diff {np.abs(d_np[..., :3] - d).max():.1e} mm")

    t_grid, _ = best(lambda: surf.grid_derivatives(np.linspace(0, 1, 1000), np.linspace(0, 1, 1000), 1))
    print(f"tensor grid 1000x1000 with r_u, r_v: qr3d {t_grid:.3f} s ({1e6 / t_grid / 1e6:.2f} M pts/s)")

    # A 37x37 code at 1.2 mm on the 80 mm wave: 4 x 37 + 7 code lines and
    # 2 x 3 transient knots per direction, inside (0.2, 0.8).
    new = np.sort(np.concatenate([np.linspace(0.22, 0.78, 4 * 37 + 7), np.linspace(0.2, 0.218, 3),
                                  np.linspace(0.782, 0.8, 3)]))
    t_ins, ref_s = best(lambda: surf.insert_knots(new, new))

    def scipy_one_by_one():
        # scipy inserts one knot per call into a curve with vector coefficients:
        # all rows of the net at once, then all columns.
        c = surf.control_points.reshape(surf.shape[0], -1)
        b = BSpline(surf.knots_u, c, 3)
        for t in new:
            b = b.insert_knot(t)
        cu = b.c.reshape(-1, surf.shape[1], 3).transpose(1, 0, 2).reshape(surf.shape[1], -1)
        b2 = BSpline(surf.knots_v, cu, 3)
        for t in new:
            b2 = b2.insert_knot(t)
        return b2

    t_sp, b2 = best(scipy_one_by_one)
    ours = ref_s.control_points
    theirs = b2.c.reshape(len(b2.c), -1, 3).transpose(1, 0, 2)
    print(f"insert {len(new)} knots per direction (37x37 code grid): qr3d {t_ins * 1e3:.1f} ms, "
          f"scipy insert_knot one by one {t_sp * 1e3:.1f} ms; ratio {t_sp / t_ins:.1f}x; "
          f"nets agree to {np.abs(ours - theirs).max():.1e} mm")


if __name__ == "__main__":
    main()
