"""The solid of a part: a watertight, outward-oriented mesh accepted by
manifold3d, within the chord tolerance of the exact volume; defects are
QR3DErrors that say where they are."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qr3d_slice.bspline import BSplineSurface
from qr3d_slice.errors import QR3DError
from qr3d_slice.model import SolidSpec
from qr3d_slice.solid import build_solid
from support.solids import example, example_spec, grooved_slab, wave_five_patches


def _gauss(knots: np.ndarray, p: int, n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    br = np.unique(knots[p:len(knots) - p])
    a, h = br[:-1, None], np.diff(br)[:, None]
    return (a + 0.5 * h * (x + 1)).ravel(), (0.5 * h * w).ravel()


def exact_volume(spec: SolidSpec) -> tuple[float, float]:
    """(volume, surface area of the B-spline surfaces) by the divergence
    theorem with F = (0, 0, z - z0): V = sum of integrals of (z - z0) n_z dA."""
    z0 = spec.base_z if spec.kind == "slab" else 0.0
    vol = area = 0.0
    for pt in spec.patches:
        s = pt.surf
        us, wu = _gauss(s.knots_u, s.degree[0])
        vs, wv = _gauss(s.knots_v, s.degree[1])
        d = s.grid_derivatives(us, vs, 1)
        n = np.cross(d[:, :, 1, 0], d[:, :, 0, 1])
        w = wu[:, None] * wv[None, :]
        vol += float(np.sum(w * (d[:, :, 0, 0, 2] - z0) * n[..., 2]))
        area += float(np.sum(w * np.linalg.norm(n, axis=2)))
    return vol, area


def _watertight(solid) -> None:
    f = solid.mesh.faces
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    fwd = {tuple(x) for x in e.tolist()}
    assert len(fwd) == len(e), "a directed edge is used twice"
    assert all((b, a) in fwd for a, b in fwd), "an edge has no opposite half-edge"


@pytest.mark.parametrize("name", ["wave", "tablet", "puck"])
def test_examples_make_closed_solids_of_the_right_volume(name):
    spec = example_spec(name)
    tol = 0.01
    solid = build_solid(spec, tol)
    import manifold3d
    assert solid.manifold.status() == manifold3d.Error.NoError
    _watertight(solid)
    assert solid.mesh.vertices.dtype == np.float64
    vol, area = exact_volume(spec)
    assert solid.volume > 0
    assert abs(solid.volume - vol) <= tol * area
    assert abs(solid.manifold.volume() - solid.volume) <= 1e-5 * solid.volume
    lo, hi = solid.bbox
    cp = np.concatenate([p.surf.control_points.reshape(-1, 3) for p in spec.patches])
    cmin, cmax = cp.min(axis=0), cp.max(axis=0)
    if spec.kind == "slab":
        assert lo[2] == pytest.approx(spec.base_z)
        cmin[2] = spec.base_z
    assert np.all(lo >= cmin - 1e-9) and np.all(hi <= cmax + 1e-9)


def test_puck_pole_and_seam_are_welded():
    spec = example_spec("puck")
    solid = build_solid(spec, 0.01)
    v = solid.mesh.vertices
    # the top cap's centre (a pole) is a single vertex, as is the bottom's
    for z in (15.0, 0.0):
        at = np.linalg.norm(v - [0.0, 0.0, z], axis=1) < 1e-9
        assert at.sum() == 1
    assert solid.manifold.genus() == 0


def test_composite_with_t_junctions_welds_watertight():
    """A fine middle patch (hundreds of knots) meets coarse patch edges."""
    patches = wave_five_patches(qr=False)
    spec = SolidSpec.slab(patches, 0.0)
    tol = 0.01
    solid = build_solid(spec, tol)
    _watertight(solid)
    single = build_solid(example_spec("wave"), tol)
    vol, area = exact_volume(spec)
    assert abs(solid.volume - vol) <= tol * area
    assert abs(solid.volume - single.volume) <= tol * area
    # the neighbours of the fine patch received its edge points: no T-junction
    # means every vertex on a shared edge is used by triangles on both sides
    assert solid.manifold.num_vert() == len(solid.mesh.vertices)


def test_grooved_surfaces_make_solids():
    for spec in (SolidSpec.slab(grooved_slab(), 0.0),
                 SolidSpec.slab(wave_five_patches(qr=True, n_modules=7), 0.0)):
        solid = build_solid(spec, 0.02)
        _watertight(solid)
        vol, area = exact_volume(spec)
        assert abs(solid.volume - vol) <= 0.02 * area


def test_open_closed_solid_names_the_open_edge():
    surfs, _ = example("puck")
    spec = SolidSpec.closed({"top": surfs["top"], "side": surfs["side"]})
    with pytest.raises(QR3DError) as e:
        build_solid(spec, 0.05)
    msg = str(e.value)
    assert "surfaces.side" in msg and "open boundary" in msg and "(" in msg
    assert "u = 1" in msg     # the side's bottom rim


def test_flipped_solid_is_an_error():
    surfs, _ = example("puck")

    def flip(s: BSplineSurface) -> BSplineSurface:
        kv = s.knots_v[-1] + s.knots_v[0] - s.knots_v[::-1]
        return BSplineSurface(s.degree, s.knots_u, kv, s.control_points[:, ::-1].copy(), None)

    spec = SolidSpec.closed({k: flip(s) for k, s in surfs.items()})
    with pytest.raises(QR3DError, match="points into"):
        build_solid(spec, 0.05)


def test_partly_meeting_edges_are_an_error():
    surfs, _ = example("puck")
    side = surfs["side"]
    cp = side.control_points.copy()
    cp[:, :3, 2] += np.array([0.0, 0.0, 0.0, 0.5])[:, None]   # lift part of the bottom rim
    spec = SolidSpec.closed({"top": surfs["top"], "side": side.with_control_points(cp),
                             "bottom": surfs["bottom"]})
    with pytest.raises(QR3DError) as e:
        build_solid(spec, 0.05)
    assert "surfaces.side" in str(e.value) or "surfaces.bottom" in str(e.value)


def test_slab_from_part_objects():
    from qr3d_slice.partfile import read_part
    part = read_part(Path(__file__).resolve().parents[1] / "examples" / "tablet.json")
    spec = part.solid_spec()
    assert spec.kind == "slab" and spec.labels == ("surfaces.top",)
    solid = build_solid(spec, 0.02)
    vol, area = exact_volume(spec)
    assert abs(solid.volume - vol) <= 0.02 * area


def puck_composite() -> SolidSpec:
    """The puck with composite surfaces: T-junctions on a closed solid (a
    coarse rim meets fine patch edges) and a closed rim edge."""
    surfs, _ = example("puck")
    halves = surfs["side"].split(v=[0.5])[0]
    fine = halves[1].insert_knots([], np.linspace(0.5, 1, 23)[1:-1])
    top = surfs["top"].split(u=[0.5])
    top_patches = [top[0][0], top[1][0].insert_knots(np.linspace(0.5, 1, 9)[1:-1], [])]
    return SolidSpec.closed({"top": top_patches, "side": [halves[0], fine],
                             "bottom": surfs["bottom"]})


def test_closed_composite_with_t_junctions():
    spec = puck_composite()
    solid = build_solid(spec, 0.01)
    _watertight(solid)
    vol, area = exact_volume(spec)
    assert abs(solid.volume - vol) <= 0.01 * area
    from qr3d_slice.slicer.section import sections
    a = sections(spec, [0.5, 7.0, 15.0])
    b = sections(example_spec("puck"), [0.5, 7.0, 15.0])
    for x, y in zip(a, b):
        assert x.is_valid and len(x.geoms) == 1
        assert x.symmetric_difference(y).area <= 1e-3 * x.length
