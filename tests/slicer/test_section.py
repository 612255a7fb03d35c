"""Direct sections of B-spline solids: vertices on the surfaces and planes,
chords within 1 um of the true curves, topology and area as Manifold.slice
of the tessellated solid (within the tessellation's error)."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
import shapely


from qr3d_slice.errors import QR3DError
from qr3d_slice.slicer.chords import project_to_contour
from qr3d_slice.slicer.marching import CONTOUR, WALL
from qr3d_slice.slicer.section import EPS_H, Slicer, section, sections
from qr3d_slice.model import SolidSpec
from qr3d_slice.solid import build_solid
from support.parts import EXAMPLES
from support.solids import example, example_spec, grooved_slab, wave_five_patches

TOL = 1e-3          # the profile's default chord_tol_mm


def _specs():
    return {
        "wave": example_spec("wave"),
        "tablet": example_spec("tablet"),
        "puck": example_spec("puck"),
        "grooved": SolidSpec.slab(grooved_slab(), 0.0),
        "wave5qr": SolidSpec.slab(wave_five_patches(qr=True, n_modules=7), 0.0),
    }


SPECS = _specs()
PLANES = {
    "wave": np.linspace(9.0, 14.0, 9),      # the surface spans 8.8999 .. 14.1000
    "tablet": np.linspace(4.1, 7.0, 7),
    "puck": np.array([0.3, 4.0, 9.99, 14.9]),
    "grooved": np.array([4.5, 4.8, 5.05, 5.3, 5.55, 5.8]),
    "wave5qr": np.array([10.3, 10.6, 11.0, 11.4, 12.0]),
}


@pytest.fixture(scope="module")
def sliced():
    out = {}
    for name, spec in SPECS.items():
        sl = Slicer(spec, TOL)
        out[name] = (sl, sl.contours(PLANES[name]))
    return out


def _normals_sin(spec, lp):
    """sin of the surface slope at each vertex (1 on a wall)."""
    s = np.ones(len(lp.xy))
    for k in np.unique(lp.patch):
        m = (lp.patch == k) & (lp.kind == CONTOUR)
        if m.any():
            n = spec.patches[k].surf.normals(lp.uv[m, 0], lp.uv[m, 1])
            s[m] = np.linalg.norm(n[:, :2], axis=1)
    return s


@pytest.mark.parametrize("name", list(SPECS))
def test_vertices_lie_on_their_surface_and_plane(sliced, name):
    spec = SPECS[name]
    sl, layers = sliced[name]
    worst_z = worst_xy = 0.0
    n = 0
    for lc in layers:
        assert lc.h == pytest.approx(lc.z - EPS_H, abs=1e-15)
        for lp in lc.loops:
            n += len(lp.xy)
            for k in np.unique(lp.patch):
                surf = spec.patches[k].surf
                m = lp.patch == k
                r = surf.evaluate(lp.uv[m, 0], lp.uv[m, 1])
                worst_xy = max(worst_xy, float(np.abs(r[:, :2] - lp.xy[m]).max()))
                c = lp.kind[m] == CONTOUR
                if c.any():
                    worst_z = max(worst_z, float(np.abs(r[c, 2] - lc.h).max()))
                w = lp.kind[m] == WALL
                if w.any():                   # wall vertices: on the boundary, below the surface
                    assert spec.kind == "slab"
                    assert np.all(r[w, 2] >= lc.h - 1e-9)
                    (u0, u1), (v0, v1) = surf.domain
                    uv = lp.uv[m][w]
                    on = (np.isclose(uv[:, 0], u0) | np.isclose(uv[:, 0], u1)
                          | np.isclose(uv[:, 1], v0) | np.isclose(uv[:, 1], v1))
                    assert on.all()
    assert n > 0
    assert worst_z <= 1e-9          # far inside the 1 um asked for
    assert worst_xy <= 1e-9


@pytest.mark.parametrize("name", list(SPECS))
def test_chords_are_within_one_micron_of_the_true_curve(sliced, name):
    spec = SPECS[name]
    sl, layers = sliced[name]
    # 1. the middle and quarter points of every chord on a surface, projected
    #    onto the contour, are within TOL of the chord
    worst = 0.0
    for lc in layers:
        for lp in lc.loops:
            a, b = np.arange(len(lp.xy)), np.roll(np.arange(len(lp.xy)), -1)
            same = ~lp.link & (lp.kind[a] == CONTOUR) & (lp.kind[b] == CONTOUR)
            assert np.all(lp.patch[a][~lp.link] == lp.patch[b][~lp.link])
            for k in np.unique(lp.patch[a[same]]):
                m = same & (lp.patch[a] == k)
                surf = spec.patches[k].surf
                for f in (0.25, 0.5, 0.75):
                    uv0 = (1 - f) * lp.uv[a[m]] + f * lp.uv[b[m]]
                    reach = np.linalg.norm(lp.uv[b[m]] - lp.uv[a[m]], axis=1)
                    uv, r, _, _, ok = project_to_contour(surf, uv0, np.full(m.sum(), lc.h), reach)
                    assert ok.all()
                    pa, pb = lp.xy[a[m]], lp.xy[b[m]]
                    ab = pb - pa
                    t = np.clip(np.einsum("ij,ij->i", r[:, :2] - pa, ab)
                                / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
                    d = np.linalg.norm(r[:, :2] - pa - t[:, None] * ab, axis=1)
                    worst = max(worst, float(d.max()))
    assert worst <= TOL
    # 2. against a 20x finer section: its vertices (exact curve points) are
    #    within TOL of our boundary, our chord midpoints within TOL of it
    ref = Slicer(spec, TOL / 20)
    for lc, rc in zip(layers, ref.contours([lc.z for lc in layers])):
        if not lc.loops:
            assert not rc.loops
            continue
        mine, theirs = sl.polygons(lc).boundary, ref.polygons(rc).boundary
        pts = np.concatenate([lp.xy for lp in rc.loops])
        assert shapely.distance(shapely.points(pts), mine).max() <= TOL
        mids = np.concatenate([0.5 * (lp.xy + np.roll(lp.xy, -1, axis=0)) for lp in lc.loops])
        assert shapely.distance(shapely.points(mids), theirs).max() <= TOL * 1.05


def _mesh_counts(cs):
    outer = holes = 0
    for p in cs.to_polygons():
        a = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
        outer += a > 0
        holes += a < 0
    return outer, holes


@pytest.mark.parametrize("name", list(SPECS))
def test_agrees_with_manifold_slice_of_the_tessellated_solid(sliced, name):
    spec = SPECS[name]
    sl, layers = sliced[name]
    mesh_tol = 0.002
    solid = build_solid(spec, mesh_tol)
    checked = 0
    for lc in layers:
        mp = sl.polygons(lc)
        assert mp.is_valid
        cs = solid.manifold.slice(lc.z)
        assert (len(mp.geoms), sum(len(g.interiors) for g in mp.geoms)) == _mesh_counts(cs)
        # the mesh is within mesh_tol of the surfaces: its section is within
        # mesh_tol / sin(slope) of ours (plus the float32 vertices)
        bound = 0.0
        for lp in lc.loops:
            seg = np.linalg.norm(np.roll(lp.xy, -1, axis=0) - lp.xy, axis=1)
            sin = np.maximum(_normals_sin(spec, lp), 0.05)
            bound += float(np.sum(seg * (mesh_tol + 1e-5) / sin))
        assert abs(mp.area - cs.area()) <= bound
        checked += 1
    assert checked == len(layers)


def test_section_has_many_holes_through_pits():
    spec = SPECS["grooved"]
    mp = section(spec, 5.3)
    holes = sum(len(g.interiors) for g in mp.geoms)
    assert holes >= 5
    assert mp.is_valid


def test_small_caps_next_to_extrema_are_found():
    """Peaks and pits are grid nodes: a plane just above the wave's lowest
    point (8.89991) cuts a tiny hole, one just below its top a tiny island."""
    spec = SPECS["wave"]
    low, high, top = sections(spec, [8.9, 14.0999, 14.1])
    assert len(low.geoms) == 1 and len(low.geoms[0].interiors) == 1
    assert 0 < 80 * 80 - low.area < 0.1
    assert len(high.geoms) == 2 and all(0 < g.area < 0.1 for g in high.geoms)   # two peaks
    assert len(top.geoms) == 1 and 0 < top.area < 0.02          # the higher one (14.10003)


def test_plane_exactly_at_a_flat_top_or_floor():
    # the puck's top cap is flat at z = 15: the plane just below it is the disc
    mp = section(SPECS["puck"], 15.0)
    r = float(np.linalg.norm(SPECS["puck"].patches[1].surf.evaluate(0.0, 0.0)[0, :2]))
    assert len(mp.geoms) == 1 and mp.area == pytest.approx(np.pi * r * r, rel=1e-3)
    assert section(SPECS["puck"], 15.0 + 1e-6).is_empty
    # a flat grooved slab: top at z = 5, pit floors at 4.4
    spec = SolidSpec.slab(grooved_slab(tilt=0.0), 0.0)
    sl = Slicer(spec)
    side = 9 * 1.2
    top, under_top, floor, over_floor, below = sl.sections([5.0, 4.9999, 4.4, 4.4001, 4.39])

    def holes(mp):
        return sum(len(g.interiors) for g in mp.geoms)

    # at the flat top: the quiet zone and the ridges are material, the pits holes
    assert top.is_valid and holes(top) == holes(under_top) >= 3
    assert 0 < under_top.area - top.area < 0.05 * top.area and top.area < side * side
    # at the flat floor of the grooves: all material; just above it, holes again
    assert floor.is_valid and holes(floor) == 0
    assert floor.area == pytest.approx(side * side, rel=1e-9)
    assert holes(over_floor) >= 3
    assert below.area == pytest.approx(side * side, rel=1e-9)
    assert section(spec, 5.0 + 1e-6).is_empty


def test_sections_in_any_order_and_outside_the_solid():
    spec = SPECS["wave"]
    zs = np.array([13.0, 0.5, 11.0, 20.0, 9.5])
    got = sections(spec, zs)
    again = sections(spec, np.sort(zs))
    for z, mp in zip(zs, got):
        k = int(np.flatnonzero(np.sort(zs) == z)[0])
        assert mp.area == pytest.approx(again[k].area, rel=1e-12)
    assert got[3].is_empty
    assert got[1].area == pytest.approx(80.0 * 80.0, rel=1e-9)   # below the surface: the footprint
    # at and below the slab's base (z = 0) there is no material
    assert all(mp.is_empty for mp in sections(spec, [0.0, -1.0]))
    assert not section(spec, 1e-6).is_empty


def test_composite_surface_sections_match_the_single_surface():
    single = example_spec("wave")
    comp = SolidSpec.slab(wave_five_patches(qr=False), 0.0)
    zs = [9.5, 11.0, 12.5]
    for a, b in zip(sections(single, zs), sections(comp, zs)):
        assert len(a.geoms) == len(b.geoms)
        assert a.symmetric_difference(b).area <= 2e-3 * a.length


def test_an_open_shell_is_an_error_naming_the_surface():
    surfs, _ = example("puck")
    half = surfs["side"].split(v=[0.5])[0][0]          # half the side: open at v = 0.5
    spec = SolidSpec.closed({"side": half})
    with pytest.raises(QR3DError) as e:
        section(spec, 7.0)
    assert "surfaces.side" in str(e.value) and "z = 7" in str(e.value)


def test_no_repair_warnings_on_good_parts(sliced):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name, (sl, layers) in sliced.items():
            for lc in layers:
                sl.polygons(lc)


def test_wave_slices_fast():
    spec = example_spec("wave")
    t = time.perf_counter()
    sl = Slicer(spec)
    zs = np.arange(0.07, sl.zmax, 0.14)
    polys = sl.sections(zs)
    dt = time.perf_counter() - t
    assert len(polys) >= 100
    assert dt < 10.0          # about 0.3 s here; generous for loaded CI machines


def test_grooved_composite_slices_without_warnings():
    spec = SolidSpec.slab(wave_five_patches(qr=True, n_modules=9), 0.0)
    sl = Slicer(spec)
    zs = np.arange(0.07, sl.zmax, 0.14)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        polys = sl.sections(zs)
    assert all(p.is_valid for p in polys)
    assert max(sum(len(g.interiors) for g in p.geoms) for p in polys) >= 5
    assert sl.unrefined == 0


def test_slice_solid_takes_the_chord_tolerance_from_the_profile(monkeypatch):
    from qr3d_slice.partfile import read_part
    from qr3d_slice.profile import replace_settings
    from qr3d_slice.slicer import slicing
    part = read_part(EXAMPLES / "tablet.json")
    spec = part.solid_spec()
    made = []

    class Recording(Slicer):
        def __init__(self, spec, chord_tol, **kw):
            made.append(chord_tol)
            super().__init__(spec, chord_tol, **kw)

    monkeypatch.setattr(slicing, "Slicer", Recording)
    coarse = replace_settings(part.profile, process={"chord_tol_mm": 0.05})
    z0 = spec.base_z                                     # the first millimetre of the tablet
    layers = {tol: slicing.slice_solid(spec, prof, (z0, z0 + 1.0))
              for tol, prof in ((0.001, part.profile), (0.05, coarse))}
    assert made == [part.profile.process.chord_tol_mm, 0.05]
    verts = {tol: sum(len(g.exterior.coords) for lt in ls for g in lt.region.geoms)
             for tol, ls in layers.items()}
    assert verts[0.05] < verts[0.001] / 3          # coarser chords, fewer of them


@pytest.fixture(scope="module")
def embedded_wave():
    """The wave with its QR code embedded by the embedding pipeline."""
    from qr3d_slice.embed.pipeline import embed
    from qr3d_slice.partfile import read_part
    part = read_part(EXAMPLES / "wave.json")
    return embed(part).part.solid_spec()


def test_embedded_qr_code_sections(embedded_wave):
    spec = embedded_wave
    assert len(spec.patches) == 5
    sl = Slicer(spec)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        layers = sl.contours([10.15, 11.27])
        polys = [sl.polygons(lc) for lc in layers]
    for lc, mp in zip(layers, polys):
        assert mp.is_valid and sum(len(g.interiors) for g in mp.geoms) >= 10
        for lp in lc.loops:
            for k in np.unique(lp.patch):
                m = (lp.patch == k) & (lp.kind == CONTOUR)
                r = spec.patches[k].surf.evaluate(lp.uv[m, 0], lp.uv[m, 1])
                assert np.abs(r[:, 2] - lc.h).max() <= 1e-9
                assert np.abs(r[:, :2] - lp.xy[m]).max() <= 1e-9


@pytest.mark.parametrize("along", ["u", "v"])
def test_an_open_piece_is_its_surface_points_from_its_head(along):
    """open_edges (a STEP part's grooved face): a contour running from one patch
    edge to another is an open Loop starting at its head, each vertex the surface
    at its (u, v).  A wall whose contour runs along v came out with x and y (and
    u and v) swapped: the loop was rolled to its head flattened."""
    from qr3d_slice.bspline import BSplineSurface
    nu, nv = 7, 4
    ku = np.r_[[0.0] * 4, np.linspace(0, 1, nu - 2)[1:-1], [1.0] * 4]
    kv = np.r_[[0.0] * 4, [1.0] * 4]
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = (i / (nu - 1), j / (nv - 1)) if along == "u" else (j / (nv - 1), i / (nu - 1))
    cp = np.stack([10 * a, 5 + 0.5 * np.sin(i), 10 * b], axis=-1)    # x, wavy y, z
    wall = BSplineSurface((3, 3), ku, kv, cp)
    sl = Slicer(SolidSpec.closed([wall], labels=["wall"]), 0.01, open_edges=True)
    (lp,) = sl.contours(np.array([5.0]))[0].loops
    assert not lp.closed
    on = wall.evaluate(lp.uv[:, 0], lp.uv[:, 1])
    assert np.abs(on[:, :2] - lp.xy).max() < 1e-9 and np.abs(on[:, 2] - 5.0).max() < 2 * EPS_H
    edge = lp.uv[[0, -1], 0 if along == "u" else 1]
    assert sorted(edge.tolist()) == [0.0, 1.0]                  # from one edge to the other
    assert np.ptp(lp.xy[:, 0]) == pytest.approx(10.0)
