"""qr3d_slice.roads: roads read back from G-code and their top view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qr3d_slice.roads import read_roads, top_height

A = math.pi * 1.75 ** 2 / 4


def e_for(w, h, length, flow=1.0):
    return w * h * length / A * flow


def synthetic() -> tuple[str, list[tuple]]:
    """A raft layer, the first part layer above a 0.15 mm gap, a second layer."""
    lines = [";FLAVOR:Marlin", ";PLACEMENT: 10.000 20.000 0.400", "M140 S80", "M109 S275",
             "G90", "M82 ; absolute extrusion", "G92 E0"]
    e = 0.0
    expect = []   # (x0, y0, x1, y1, z, w, h, layer, feature)

    def road(x0, y0, x1, y1, z, w, h, layer, feat, extra=""):
        nonlocal e
        e += e_for(w, h, math.hypot(x1 - x0, y1 - y0))
        lines.append(f"G1{extra} X{x1:.3f} Y{y1:.3f} E{e:.5f}")
        expect.append((x0, y0, x1, y1, z, w, h, layer, feat))

    lines += [";LAYER:-1", "G0 F1500 Z0.250", "G0 F7200 X0 Y0", ";TYPE:SUPPORT"]
    road(0, 0, 10, 0, 0.25, 0.8, 0.25, -1, "SUPPORT", extra=" F1200")
    road(10, 0, 10, 5, 0.25, 0.8, 0.25, -1, "SUPPORT")
    # retract, travel with hop, unretract: none is a road
    lines += ["G1 F2160 E%.5f" % (e - 1.0), ";LAYER:0", "G0 F1500 Z0.600",
              "G0 F7200 X1.000 Y1.000", "G1 F2160 E%.5f" % e, ";TYPE:WALL-OUTER"]
    # first part layer: z 0.6, part bottom (dz) 0.4 -> h 0.2
    road(1, 1, 4, 5, 0.6, 0.45, 0.2, 0, "WALL-OUTER", extra=" F1200")
    lines += [";TYPE:SKIN"]
    road(4, 5, 4, 9, 0.6, 0.3, 0.2, 0, "SKIN")
    lines += ["G1 X4.000 Y9.000 E%.5f" % (e + 0.1)]   # E without motion: not a road
    e += 0.1
    lines += ["G92 E0", ";LAYER:1"]
    e = 0.0
    lines += ["G0 Z0.790 ; next layer", "G0 X0 Y0", ";TYPE:FILL"]
    road(0, 0, 2, 2, 0.79, 0.4, 0.19, 1, "FILL", extra=" F3000")
    # relative extrusion for a while
    lines += ["M83"]
    de = e_for(0.5, 0.19, 3.0)
    lines += [f"G1 X2.000 Y5.000 E{de:.5f}"]
    expect.append((2, 2, 2, 5, 0.79, 0.5, 0.19, 1, "FILL"))
    lines += ["M82", "G92 E0", "G91", "G1 E-1 F2000", "G1 Z10", "G90", "M104 S0"]
    return "\n".join(lines) + "\n", expect


def test_roads_recovered():
    text, expect = synthetic()
    r = read_roads(text)
    assert len(r) == len(expect)
    ex = np.array([t[:7] for t in expect], float)
    np.testing.assert_allclose(r.x0, ex[:, 0], atol=1e-9)
    np.testing.assert_allclose(r.y0, ex[:, 1], atol=1e-9)
    np.testing.assert_allclose(r.x1, ex[:, 2], atol=1e-9)
    np.testing.assert_allclose(r.y1, ex[:, 3], atol=1e-9)
    np.testing.assert_allclose(r.z, ex[:, 4], atol=1e-9)
    np.testing.assert_allclose(r.height, ex[:, 6], atol=1e-9)
    # E is written to 5 decimals: widths to about 1e-4 relative
    np.testing.assert_allclose(r.width, ex[:, 5], rtol=2e-3)
    assert list(r.layer) == [t[7] for t in expect]
    assert list(r.feature) == [t[8] for t in expect]
    assert r.placement == (10.0, 20.0, 0.4)
    np.testing.assert_allclose(r.length, np.hypot(ex[:, 2] - ex[:, 0], ex[:, 3] - ex[:, 1]))


def test_flow_and_filament():
    text, expect = synthetic()
    r = read_roads(text, flow=0.5)
    np.testing.assert_allclose(r.width, [2 * t[5] for t in expect], rtol=2e-3)
    r = read_roads(text, filament_mm=2.85)
    np.testing.assert_allclose(r.width, [t[5] * (2.85 / 1.75) ** 2 for t in expect], rtol=2e-3)


def test_no_raft_no_comments():
    """No placement and no ;LAYER: comments: layers counted by z, the first
    from the bed; no ;TYPE: gives ''."""
    e1 = e_for(0.4, 0.2, 10)
    e2 = e1 + e_for(0.4, 0.15, 10)
    text = "\n".join(["G92 E0", "G0 X0 Y0 Z0.2", f"G1 X10 Y0 E{e1:.5f}",
                      "G0 Z0.35", f"G1 X0 E{e2:.5f}"])
    r = read_roads(text)
    assert r.placement is None
    assert list(r.layer) == [0, 1]
    assert list(r.feature) == ["", ""]
    np.testing.assert_allclose(r.height, [0.2, 0.15])
    np.testing.assert_allclose(r.width, [0.4, 0.4], rtol=1e-3)
    np.testing.assert_allclose(r.x1, [10, 0])


def test_crlf_and_lowercase():
    e1 = e_for(0.4, 0.2, 5)
    text = f"g92 e0\r\ng0 x0 y0 z0.2\r\ng1 x5 y0 e{e1:.5f} ; a comment with X99 E99\r\n"
    r = read_roads(text)
    assert len(r) == 1
    np.testing.assert_allclose([r.x1[0], r.width[0]], [5, 0.4], rtol=1e-3)


def test_to_part_and_select():
    text, _ = synthetic()
    r = read_roads(text)
    p = r.to_part()
    np.testing.assert_allclose(p.x0, r.x0 - 10)
    np.testing.assert_allclose(p.y1, r.y1 - 20)
    np.testing.assert_allclose(p.z, r.z - 0.4)
    s = r.select(r.feature == "SKIN")
    assert len(s) == 1 and s.layer[0] == 0


def make_roads(segs):
    """segs: (x0, y0, x1, y1, z, w) -> Roads with exactly these widths."""
    from qr3d_slice.roads import Roads
    a = np.array(segs, float)
    n = len(a)
    return Roads(x0=a[:, 0], y0=a[:, 1], x1=a[:, 2], y1=a[:, 3], z=a[:, 4], width=a[:, 5],
                 height=np.full(n, 0.2), layer=np.zeros(n, int), feature=np.full(n, "SKIN"),
                 line=np.arange(n), e=np.ones(n))


def test_capsule_raster_exact():
    # a horizontal road of width 1 from (1, 1) to (3, 1) at z 0.2 and a
    # higher vertical road of width 0.5 from (2, 0) to (2, 2.5) at z 0.4
    r = make_roads([(1, 1, 3, 1, 0.2, 1.0), (2, 0, 2, 2.5, 0.4, 0.5)])
    H = top_height(r, 0.0, 0.0, 0.25, 17, 13)     # samples at 0, 0.25, .. 4 x 0 .. 3
    want = np.full((17, 13), np.nan)
    for i in range(17):
        for j in range(13):
            x, y = 0.25 * i, 0.25 * j
            t = min(max(x, 1.0), 3.0)
            if math.hypot(x - t, y - 1.0) <= 0.5 + 1e-12:
                want[i, j] = 0.2
            t = min(max(y, 0.0), 2.5)
            if math.hypot(x - 2.0, y - t) <= 0.25 + 1e-12:
                want[i, j] = 0.4
    np.testing.assert_array_equal(np.isnan(H), np.isnan(want))
    np.testing.assert_allclose(H[~np.isnan(H)], want[~np.isnan(want)])
    # hand values: round ends, edges, the crossing
    assert H[2, 4] == pytest.approx(0.2)             # (0.5, 1.0): the end cap's tip
    assert np.isnan(H[2, 5])                          # (0.5, 1.25): outside the cap
    assert H[3, 5] == pytest.approx(0.2)             # (0.75, 1.25): d = 0.354 < 0.5
    assert np.isnan(H[3, 6])                          # (0.75, 1.5): d = 0.559 > 0.5
    assert H[8, 4] == pytest.approx(0.4)             # (2, 1): the crossing, higher wins
    assert H[8, 11] == pytest.approx(0.4)            # (2, 2.75): the vertical road's cap
    assert np.isnan(H[8, 12])                         # (2, 3.0)
    assert H[9, 6] == pytest.approx(0.4)             # (2.25, 1.5): on the 0.25 radius
    assert np.isnan(H[16, 4])                         # (4, 1): beyond the right cap (3.5)
    assert H[14, 4] == pytest.approx(0.2)            # (3.5, 1): the right cap's tip


def test_raster_long_diagonal_and_offgrid():
    """A long diagonal road (split into pieces inside) and a grid origin off
    the roads: the raster equals the brute-force distance test."""
    r = make_roads([(0.3, 0.1, 19.7, 13.9, 0.3, 0.45), (5, 12, 5.05, 12, 0.5, 0.4)])
    x0, y0, dx, nx, ny = -0.37, -0.21, 0.113, 190, 140
    H = top_height(r, x0, y0, dx, nx, ny)
    px = x0 + dx * np.arange(nx)[:, None]
    py = y0 + dx * np.arange(ny)[None, :]
    want = np.full((nx, ny), np.nan)
    for k in range(len(r)):
        ax, ay, bx, by = r.x0[k], r.y0[k], r.x1[k], r.y1[k]
        ex, ey = bx - ax, by - ay
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0, 1)
        d = np.hypot(px - ax - t * ex, py - ay - t * ey)
        inside = d <= r.width[k] / 2
        want = np.where(inside, np.fmax(want, r.z[k]), want)
    np.testing.assert_array_equal(np.isnan(H), np.isnan(want))
    np.testing.assert_allclose(H[~np.isnan(H)], want[~np.isnan(want)])


def test_raster_speed():
    """~400k short roads on a 500 x 500 grid in seconds."""
    import time
    rng = np.random.default_rng(1)
    n = 400_000
    x0 = rng.uniform(0, 60, n)
    y0 = rng.uniform(0, 60, n)
    ang = rng.uniform(0, 2 * np.pi, n)
    L = rng.uniform(0.1, 2.0, n)
    r = make_roads(np.column_stack([x0, y0, x0 + L * np.cos(ang), y0 + L * np.sin(ang),
                                    rng.uniform(0, 10, n), np.full(n, 0.4)]))
    t = time.perf_counter()
    H = top_height(r, 0.0, 0.0, 0.12, 500, 500)
    took = time.perf_counter() - t
    assert np.isfinite(H).mean() > 0.9
    assert took < 30.0, took   # ~4 s on one free core


def test_parse_speed():
    """A 400k-line file parses in a few seconds, every road recovered."""
    import time
    n = 400_000
    rng = np.random.default_rng(2)
    x = np.round(rng.uniform(0, 100, n), 3)
    y = np.round(rng.uniform(0, 100, n), 3)
    L = np.hypot(np.diff(x), np.diff(y))
    e = np.concatenate([[0.0], np.cumsum(e_for(0.4, 0.2, L))])
    body = [f"G1 X{a:.3f} Y{b:.3f} E{c:.5f}" for a, b, c in zip(x, y, e)]
    text = "\n".join([";LAYER:0", "G92 E0", "G0 Z0.2", ";TYPE:SKIN", *body]) + "\n"
    t = time.perf_counter()
    r = read_roads(text)
    took = time.perf_counter() - t
    assert len(r) == n - 1
    ok = L > 0.01      # widths of very short moves suffer from the 3-decimal rounding
    np.testing.assert_allclose(r.width[ok], 0.4, rtol=0.05)
    assert (r.feature == "SKIN").all() and (r.layer == 0).all()
    assert took < 10.0, took
