"""The embedding end to end: the surface is unchanged outside the transient
zone, the grooves reproduce the QR matrix module for module, seen along -k,
and the result is a part file that reads again."""

import json

import numpy as np
import pytest

from qr3d_slice.embed.pipeline import embed
from qr3d_slice.errors import QR3DError
from qr3d_slice.partfile import part_from_dict, part_to_dict
from qr3d_slice.projection import closest_point
from support.embedding import load, module_depths
from support.parts import EXAMPLES
TRANSIENT_TOL_MM = 0.005   # deviation of the re-netted middle patch from the original


@pytest.fixture(scope="module")
def wave():
    part = load("wave")
    return part, embed(part)


@pytest.fixture(scope="module")
def tablet():
    # The paper's TABLET: Ob_lim 0.20 -> 2 offsets (here 3).  The example asks
    # 0.18 (3 in the paper); 0.15 needs 4, which this 4-7 mm thin tablet
    # cannot take (see docs/embedding.md).
    part = load("tablet", ob_lim=0.20)
    return part, embed(part)


@pytest.fixture(scope="module")
def puck():
    part = load("puck")      # the code's centre is the cap's pole
    return part, embed(part)


@pytest.mark.parametrize("fixture", ["wave", "tablet", "puck"])
def test_grooves_reproduce_the_matrix(fixture, request):
    part, emb = request.getfixturevalue(fixture)
    depth = module_depths(emb)
    lm = emb.grid.module_mm
    dark = emb.grid.matrix
    seen = depth > 0.5 * lm
    assert np.array_equal(seen, dark), f"{(seen != dark).sum()} modules misread"
    # Black modules are grooved at least one module deep at their centres,
    # white ones untouched (a white centre is more than 0.5 module from any
    # groove's offset control points).
    assert depth[dark].min() >= 0.99 * lm
    assert np.abs(depth[~dark]).max() <= TRANSIENT_TOL_MM


@pytest.mark.parametrize("fixture", ["wave", "tablet"])
def test_unchanged_outside_the_transient_zone(fixture, request):
    part, emb = request.getfixturevalue(fixture)
    orig = emb.original
    for patch in (emb.refined.left, emb.refined.right, emb.refined.bottom, emb.refined.top):
        (u0, u1), (v0, v1) = patch.domain
        us, vs = np.linspace(u0, u1, 40), np.linspace(v0, v1, 40)
        assert np.abs(patch.grid(us, vs) - orig.grid(us, vs)).max() <= 1e-6


@pytest.mark.parametrize("fixture", ["wave", "tablet"])
def test_transient_zone_close_and_borders_exact(fixture, request):
    part, emb = request.getfixturevalue(fixture)
    mid, orig = emb.grooves.middle, emb.original
    (u0, u1), (v0, v1) = mid.domain
    ku, kv = emb.knots.u, emb.knots.v
    # Samples in the transient ring: inside the patch, outside the code + buffer.
    us, vs = np.linspace(u0, u1, 121), np.linspace(v0, v1, 121)
    uu, vv = np.meshgrid(us, vs, indexing="ij")
    ring = ~((uu > ku[0]) & (uu < ku[-1]) & (vv > kv[0]) & (vv < kv[-1]))
    pts = mid.evaluate(uu[ring], vv[ring])
    assert closest_point(orig, pts).distance.max() <= TRANSIENT_TOL_MM
    # The borders: same points and same first derivatives as the original
    # (the neighbours are exact pieces of it): C1 where the original is.
    t = np.linspace(0, 1, 50)
    for u, v in ((np.full(50, u0), v0 + (v1 - v0) * t), (np.full(50, u1), v0 + (v1 - v0) * t),
                 (u0 + (u1 - u0) * t, np.full(50, v0)), (u0 + (u1 - u0) * t, np.full(50, v1))):
        a = mid.derivatives(u, v, order=1)
        b = orig.derivatives(u, v, order=1)
        assert np.abs(a[:, 0, 0] - b[:, 0, 0]).max() <= 1e-9
        assert np.abs(a[:, 1, 0] - b[:, 1, 0]).max() <= 1e-6 * np.abs(b[:, 1, 0]).max()
        assert np.abs(a[:, 0, 1] - b[:, 0, 1]).max() <= 1e-6 * np.abs(b[:, 0, 1]).max()


def test_obscurance_loop_meets_the_limit(wave):
    part, emb = wave
    gr = emb.grooves
    assert gr.n_lim_global >= 50.0
    assert (gr.w < part.qr.ob_lim).mean() * 100 == pytest.approx(gr.n_lim_global)
    assert gr.depth.max() == pytest.approx(gr.global_offsets * emb.grid.module_mm)
    # the part keeps at least one module of material under the deepest groove
    assert gr.min_thickness >= emb.grid.module_mm


def test_embedded_document_reads_again_and_is_not_embedded_twice(wave, tmp_path):
    part, emb = wave
    again = part_from_dict(part_to_dict(emb.part), file="embedded.json", base_dir=EXAMPLES)
    assert again.qr.embedded.modules == 33 and again.qr.embedded.code_patch == 2
    assert len(again.surfaces["top"].patches) == 5
    with pytest.raises(QR3DError, match="embedded already"):
        embed(again)


def test_local_offsets_deepen_only_the_open_points():
    part = load("wave", local_offsets=2)
    emb = embed(part)
    gr = emb.grooves
    assert gr.local_offsets == 2 and gr.n_lim_local >= gr.n_lim_global
    lm = emb.grid.module_mm
    deep = gr.depth[gr.offset_mask]
    assert set(np.round(np.unique(deep) / lm).astype(int)) <= {gr.global_offsets,
                                                              gr.global_offsets + 1,
                                                              gr.global_offsets + 2}
    assert (deep > gr.global_offsets * lm + 1e-9).any()


def test_at_given_as_a_point_matches_uv():
    base = load("wave")
    top = base.surfaces["top"]
    p = top.evaluate([0.5], [0.5])[0] + 0.5 * top.normals([0.5], [0.5])[0]  # 0.5 mm off it
    part = load("wave", at={"point": p.tolist()}, max_offsets=1, ob_lim=0.9)
    emb = embed(part)
    assert np.allclose(emb.uv0, (0.5, 0.5), atol=1e-9)


def test_a_code_larger_than_the_surface_says_by_how_much():
    with pytest.raises(QR3DError, match=r"mm"):
        embed(load("wave", module_mm=3.0))


def test_a_code_too_close_to_the_edge_says_by_how_much():
    with pytest.raises(QR3DError, match=r"mm (more room|beyond)"):
        embed(load("wave", at={"uv": [0.2, 0.5]}))


def test_grooves_that_would_break_through_fail():
    doc = json.loads((EXAMPLES / "wave.json").read_text())
    doc["solid"]["base_z"] = 5.0   # the wave's top dips to ~8.8 mm: thin material
    part = part_from_dict(doc, file="thin.json", base_dir=EXAMPLES)
    with pytest.raises(QR3DError, match="break through"):
        embed(part)


def test_pole_cap_is_renetted_exactly_on_its_boundary(puck):
    part, emb = puck
    assert emb.frame.pole
    cap = part.surfaces["top"]
    # The four ring patches end on the cap's boundary circle (r = 20 mm, z = 15).
    for ring in (emb.refined.left, emb.refined.right, emb.refined.bottom, emb.refined.top):
        (u0, u1), (v0, v1) = ring.domain
        outer = ring.evaluate(np.linspace(u0, u1, 50), np.full(50, v1))
        ref = closest_point(cap, outer)
        assert ref.distance.max() <= 1e-9
        assert np.allclose(ref.uv[:, 0], 1.0)          # u = 1 is the cap's rim
    # The flat cap stays flat outside the grooves.
    for p in emb.patches:
        if p is not emb.grooves.middle:
            assert np.allclose(p.control_points[..., 2], 15.0)
