"""Acceptance: the embedded QR code survives slicing.

"Every groove of a black module stays open, every white wall between
grooves is printed": the G-code's extruded roads are rasterised into the
top-view height of the print (qr3d_slice.roads) and every module is
classified by its depth below the local top -- the original (ungrooved)
surface above the module's centre, in machine coordinates.  A module is
dark when the printed top at its centre (the highest road within 0.3 l_m)
is more than 0.5 l_m below it.  100 % of the modules must match the code's
matrix, on the wave and on the tablet.

The G-code is `qr3d slice examples/NAME.json`'s, at the example's own
settings: the one the golden test checks (made once per session).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import LinearNDInterpolator

from qr3d_slice.embed.pipeline import embed
from qr3d_slice.partfile import part_from_dict
from qr3d_slice.roads import read_roads, top_height

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SAMPLE_R = 0.3      # l_m: the window around a module's centre (max height)
DARK_DEPTH = 0.5    # l_m: deeper than this below the local top is dark
RASTER_PER_MODULE = 10


def _part(name: str):
    path = EXAMPLES / f"{name}.json"
    return part_from_dict(json.loads(path.read_text()), file=str(path), base_dir=path.parent, path=path)


def _surface_over(emb, x, y) -> np.ndarray:
    """The original surface's points above the code's planar points (x, y),
    along the frame's k (the grooves' direction), part coordinates."""
    surf = emb.original
    (u0, u1), (v0, v1) = surf.domain
    us, vs = np.linspace(u0, u1, 301), np.linspace(v0, v1, 301)
    pts = surf.grid(us, vs).reshape(-1, 3)
    loc = emb.frame.to_local(pts)
    half = emb.grid.half_extent + 3 * emb.grid.module_mm
    near = (np.abs(loc[:, 0]) < half) & (np.abs(loc[:, 1]) < half)
    zloc = LinearNDInterpolator(loc[near, :2], loc[near, 2])(x, y)
    assert np.isfinite(zloc).all()
    return emb.frame.to_world(x, y, zloc)


def classify(name: str, gcode: Path) -> dict:
    emb = embed(_part(name))        # the embedding the slice made (it is deterministic)
    roads = read_roads(gcode.read_text())

    lm = emb.grid.module_mm
    cx, cy = emb.grid.module_centres()
    top = _surface_over(emb, cx, cy) + np.array(roads.placement)  # machine
    mx, my, mz = top[..., 0], top[..., 1], top[..., 2]

    # raster the code's region: 10 samples per module
    dx = lm / RASTER_PER_MODULE
    pad = 2 * lm
    x0, y0 = mx.min() - pad, my.min() - pad
    nx = int(np.ceil((mx.max() + pad - x0) / dx)) + 1
    ny = int(np.ceil((my.max() + pad - y0) / dx)) + 1
    H = top_height(roads, x0, y0, dx, nx, ny)

    # the printed top at each centre: the highest sample within 0.3 l_m
    k = int(np.floor(SAMPLE_R * lm / dx))
    di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    disc = di ** 2 + dj ** 2 <= (SAMPLE_R * lm / dx) ** 2
    di, dj = di[disc], dj[disc]
    ci = np.rint((mx - x0) / dx).astype(int)
    cj = np.rint((my - y0) / dx).astype(int)
    win = H[ci[..., None] + di, cj[..., None] + dj]
    floor = np.fmax.reduce(win, axis=-1)          # NaN only if no road at all
    depth = mz - np.where(np.isnan(floor), -np.inf, floor)
    dark = depth > DARK_DEPTH * lm
    want = emb.grid.matrix
    return dict(name=name, lm=lm, n=want.size, match=float((dark == want).mean()),
                wrong=np.argwhere(dark != want), depth=depth, want=want,
                black_min=float(depth[want].min()), white_max=float(depth[~want].max()),
                white_min=float(depth[~want].min()))


def _report(c):
    print(f"\n{c['name']}: {c['n']} modules of {c['lm']:g} mm, {100 * c['match']:.2f} % right; "
          f"black depth >= {c['black_min']:.3f} mm, white depth {c['white_min']:.3f} .. "
          f"{c['white_max']:.3f} mm (threshold {DARK_DEPTH * c['lm']:.3f} mm)")


@pytest.mark.parametrize("which", ["wave", "tablet"])
def test_every_module_survives(which, example_gcode):
    c = classify(which, example_gcode(which))
    _report(c)
    assert c["match"] == 1.0, (
        f"{len(c['wrong'])} modules misread at [row, col] {c['wrong'][:10].tolist()}; "
        f"their depths {c['depth'][tuple(c['wrong'][:10].T)].round(3).tolist()} mm")
    # the margins, so a regression shows before it flips a module
    assert c["black_min"] > DARK_DEPTH * c["lm"]
    assert c["white_max"] < DARK_DEPTH * c["lm"]
