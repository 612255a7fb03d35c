"""The Open CASCADE core (qr3d_slice.brep): STEP in and out, faces as our
B-splines, where a point and a code sit on a face, putting a grooved patch
back, and exact sections.  Parts are built in code (support.step_parts) and
go through a STEP file first, as a user's part would."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from OCP.BRep import BRep_Tool
from OCP.BRepClass3d import BRepClass3d_SolidClassifier
from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
from OCP.gp import gp_Pnt
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_IN, TopAbs_OUT, TopAbs_VERTEX
from OCP.TopExp import TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import TopoDS
from support import step_parts as sp
from support.step_parts import enclosed

from qr3d_slice import brep
from qr3d_slice.bspline import BSplineSurface, greville
from qr3d_slice.errors import QR3DError


def shapes(shape, kind):
    ex = TopExp_Explorer(shape, kind)
    while ex.More():
        yield ex.Current()
        ex.Next()


@pytest.fixture(scope="session")
def step_dir(tmp_path_factory):
    """Every test part written once as STEP (mm, AP214)."""
    d = tmp_path_factory.mktemp("step")
    for name, make in sp.PARTS.items():
        sp.write(make(), d / f"{name}.step")
    return d


@pytest.fixture(scope="session")
def read(step_dir):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = brep.read_step(step_dir / f"{name}.step")
        return cache[name]
    return get


def face_of(part: brep.BrepSolid, kind: str, where=lambda fs: True) -> int:
    """Index of the first face of this OCCT surface kind meeting `where`."""
    for i, f in enumerate(part.faces):
        fs = brep.face_surface(f)
        if fs.kind == kind and where(fs):
            return i
    raise LookupError(kind)


def normal_z(fs) -> float:
    (u0, u1), (v0, v1) = fs.surface.domain
    return float(fs.surface.normals([(u0 + u1) / 2], [(v0 + v1) / 2])[0, 2])


# ---------------------------------------------------------------- reading

@pytest.mark.parametrize("schema", ["AP203", "AP214IS", "AP242DIS"])
def test_reads_every_schema(tmp_path, schema):
    solid = sp.filleted_plate()
    path = sp.write(solid, tmp_path / "plate.step", schema=schema)
    part = brep.read_step(path)
    assert part.file == str(path) and part.unit == "millimetre" and part.unit_mm == 1.0
    assert len(part.faces) == sum(1 for _ in shapes(solid, TopAbs_FACE))
    assert brep.is_valid(part.solid) and brep.is_closed(part.solid)
    assert brep.volume(part.solid) == pytest.approx(brep.volume(solid), rel=1e-9)


def test_a_file_in_inches_reads_back_in_mm(tmp_path):
    path = sp.write(sp.plate((60.0, 40.0, 8.0)), tmp_path / "inch.step", unit="INCH")
    text = path.read_text()
    assert "CONVERSION_BASED_UNIT('INCH'" in text
    xs = [float(m) for m in re.findall(r"CARTESIAN_POINT\('',\(([-\d.E+]+),", text)]
    assert max(xs) == pytest.approx(60.0 / 25.4, rel=1e-9)        # written in inches
    part = brep.read_step(path)
    assert (part.unit, part.unit_mm) == ("INCH", pytest.approx(25.4))
    pts = np.array([BRep_Tool.Pnt_s(TopoDS.Vertex(v)).Coord()
                    for v in shapes(part.solid, TopAbs_VERTEX)])
    assert np.allclose(pts.max(axis=0) - pts.min(axis=0), [60.0, 40.0, 8.0], atol=1e-9)
    assert brep.volume(part.solid) == pytest.approx(60 * 40 * 8, rel=1e-9)


def _box_text(tmp_path):
    return sp.write(sp.plate((10.0, 10.0, 10.0)), tmp_path / "box.step").read_text()


def _bad(kind, tmp_path):
    """A bad STEP file of the given kind; returns its path."""
    p = tmp_path / f"{kind}.step"
    box = _box_text(tmp_path)
    if kind == "missing":
        return tmp_path / "nowhere.step"
    if kind == "folder":
        p.mkdir()
    elif kind == "empty":
        p.write_text("")
    elif kind == "not_step":
        p.write_text("solid cube\n  facet normal 0 0 1\nendsolid\n")
    elif kind == "truncated":
        p.write_text(box[: len(box) // 2])
    elif kind == "no_data":
        p.write_text(box[: box.index("DATA;") + 5] + "\nENDSEC;\nEND-ISO-10303-21;\n")
    elif kind == "damaged":         # a dangling reference: OCCT would crash on it
        p.write_text(re.sub(r"CLOSED_SHELL\('',\(", "CLOSED_SHELL('',(#999999,", box, count=1))
    elif kind == "no_solid":
        f = next(shapes(sp.plate(), TopAbs_FACE))
        sp.write(f, p)
    elif kind == "several_solids":
        from OCP.BRep import BRep_Builder
        from OCP.TopoDS import TopoDS_Compound
        c = TopoDS_Compound()
        b = BRep_Builder()
        b.MakeCompound(c)
        b.Add(c, sp.plate())
        b.Add(c, sp.sphere(5.0, (100.0, 0.0, 0.0)))
        sp.write(c, p)
    elif kind == "open_shell":      # the box's closed shell with one face left out
        p.write_text(re.sub(r"CLOSED_SHELL\('',\((#\d+,(?:#\d+,)*)#\d+\)\)",
                            lambda m: f"CLOSED_SHELL('',({m.group(1)[:-1]}))", box, count=1))
    elif kind == "unknown_unit":
        p.write_text(box.replace("SI_UNIT(.MILLI.,.METRE.)", "SI_UNIT(.MILLI.,.GRAM.)"))
    return p


@pytest.mark.parametrize("kind, says", [
    ("missing", "cannot read"), ("folder", "is a folder"), ("empty", "is empty"),
    ("not_step", "is not a STEP file"), ("truncated", "is truncated"),
    ("no_data", "holds no data"), ("damaged", "is damaged: "),
    ("no_solid", "holds no solid"), ("several_solids", "several solids (2)"),
    ("open_shell", "open shell (4 edges"), ("unknown_unit", "unknown length unit (milligram"),
])
def test_bad_step_files_say_what_is_wrong(tmp_path, capfd, kind, says):
    path = _bad(kind, tmp_path)
    capfd.readouterr()
    with pytest.raises(QR3DError) as err:
        brep.read_step(path)
    assert (err.value.file, err.value.path) == (str(path), "step")
    assert says in err.value.message
    out = capfd.readouterr()
    assert out.out == ""            # nothing of OCCT's on stdout (G-code may go there)


# ---------------------------------------------------------------- surfaces

KINDS = {"Plane", "CylindricalSurface", "ConicalSurface", "SphericalSurface", "ToroidalSurface",
         "SurfaceOfRevolution", "SurfaceOfLinearExtrusion", "BSplineSurface"}


def test_faces_as_exact_outward_bsplines(read):
    seen = set()
    for name in ("bottle", "lofted_top", "extruded_profile", "sphere", "filleted_plate"):
        part = read(name)
        for i, face in enumerate(part.faces):
            fs = brep.face_surface(face)
            s = fs.surface
            seen.add(fs.kind)
            (u0, u1), (v0, v1) = s.domain
            us, vs = np.linspace(u0, u1, 9), np.linspace(v0, v1, 7)
            ours = s.grid(us, vs).reshape(-1, 3)
            uv = np.array([(u, v) for u in us for v in vs])
            theirs = np.array([fs.geom.Value(a, b).Coord() for a, b in fs.geom_uv(uv)])
            assert np.abs(ours - theirs).max() < 1e-9, (name, i)
            # ... and on the face's own (analytic) surface
            orig = BRep_Tool.Surface_s(face)
            far = max(GeomAPI_ProjectPointOnSurf(gp_Pnt(*p), orig).LowerDistance() for p in ours[::5])
            assert far < 1e-9, (name, i, fs.kind)
            # put back in OCCT's parameters, it is the conversion again
            back = fs.to_geom(s)
            assert max(back.Value(a, b).Distance(fs.geom.Value(a, b))
                       for a, b in fs.geom_uv(uv[::4])) < 1e-12
            # the normal points out of the solid (at the domain's centre, inside these faces)
            p = s.evaluate([(u0 + u1) / 2], [(v0 + v1) / 2])[0]
            n = s.normals([(u0 + u1) / 2], [(v0 + v1) / 2])[0]
            out = BRepClass3d_SolidClassifier(part.solid, gp_Pnt(*(p + 1e-3 * n)), 1e-7).State()
            inn = BRepClass3d_SolidClassifier(part.solid, gp_Pnt(*(p - 1e-3 * n)), 1e-7).State()
            assert (out, inn) == (TopAbs_OUT, TopAbs_IN), (name, i, fs.kind, fs.flipped)
            assert brep.face_bspline(face).shape == s.shape
    assert seen >= KINDS
    assert any(brep.face_surface(f).flipped for f in read("lofted_top").faces)


def test_a_half_cylinder_does_not_pass_for_keeping_its_parameters():
    """A half turn's conversion is two quarter-circle arcs, whose rational
    parameter runs with the angle only at their ends and middles: 5 evenly spaced
    samples of [0, pi] all fall there.  face_surface took the conversion for the
    face's own parameters, and a code's hole in such a face got pcurves 0.3 mm off
    the cylinder (an invalid solid after the whole embedding)."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    half = sp._solid(BRepPrimAPI_MakeCylinder(20.0, 60.0, math.pi).Shape())
    side = [brep.face_surface(f) for f in brep.BrepSolid.of(half).faces
            if type(BRep_Tool.Surface_s(f)).__name__ == "Geom_CylindricalSurface"]
    assert len(side) == 1 and not side[0].same_parameters
    fs = side[0]
    ((u0, u1), _), t = fs.surface.domain, 0.3
    got = fs.face_uv([(u0 + t * (u1 - u0), 30.0)])[0]
    p = fs.surface.evaluate([u0 + t * (u1 - u0)], [30.0])[0]
    assert np.linalg.norm(BRep_Tool.Surface_s(fs.face).Value(*got).Coord() - p) < 1e-9


# ---------------------------------------------------------------- where

def test_face_nearest_a_point(read):
    part = read("plate_with_hole")
    i, d, uv = brep.face_nearest(part, (25.0, 20.0, 8.2))
    fs = brep.face_surface(part.faces[i])
    assert d == pytest.approx(0.2, abs=1e-9) and normal_z(fs) == pytest.approx(1.0)
    assert np.allclose(fs.surface.evaluate([uv[0]], [uv[1]])[0], [25.0, 20.0, 8.0], atol=1e-9)
    j, d, _ = brep.face_nearest(part, (0.5, 20.0, 4.0))
    assert d == pytest.approx(0.5) and j != i
    bottle = read("bottle")
    k, d, uv = brep.face_nearest(bottle, (15.3, 0.0, 15.0))
    fs = brep.face_surface(bottle.faces[k])
    assert fs.kind == "CylindricalSurface" and d == pytest.approx(0.3, abs=1e-9)
    assert np.allclose(fs.surface.evaluate([uv[0]], [uv[1]])[0], [15.0, 0.0, 15.0], atol=1e-7)


@pytest.mark.parametrize("point, far", [((25.0, 20.0, 10.0), "2 mm"),
                                        ((48.0, 20.0, 8.5), "4.03 mm")])   # over the hole
def test_a_point_off_the_part_is_an_error(read, point, far):
    with pytest.raises(QR3DError) as err:
        brep.face_nearest(read("plate_with_hole"), point)
    assert err.value.path == "qr.at.point" and far in err.value.message
    assert "within 1 mm" in err.value.message


@pytest.mark.parametrize("xs, ys, expected", [
    ((22, 38), (12, 28), 6.0),      # the hole is nearest: 48 - 38 - 4
    ((26, 34), (16, 24), 10.0),     # still the hole (48 - 34 - 4); the long edges are 16 away
    ((15, 45), (5, 35), -1.0),      # its side runs 1 mm into the hole
    ((22, 38), (-3, 13), -3.0),     # 3 mm beyond the plate's edge
    ((5, 55), (-5, 45), -11.0),     # the hole lies inside it, 11 mm from its side
])
def test_code_clearance_on_a_plate_with_a_hole(read, xs, ys, expected):
    part = read("plate_with_hole")
    i, _, (u, v) = brep.face_nearest(part, (30.0, 20.0, 8.0))      # u, v = x, y here
    assert (u, v) == pytest.approx((30.0, 20.0))
    outline = brep.rectangle_outline(xs, ys, 32)
    assert brep.code_clearance(part.faces[i], outline) == pytest.approx(expected, abs=1e-6)


def test_code_clearance_on_a_cylinder(read):
    """The bottle's body (z from 2 to 30, its seam at angle 0): the 3D
    distance to the rims and the seam."""
    bottle = read("bottle")
    fs = brep.face_surface(bottle.faces[face_of(bottle, "CylindricalSurface",
                                                lambda f: f.surface.domain[1][1] > 20)])
    (u0, u1), _ = fs.surface.domain
    outline = brep.rectangle_outline((u0 + 0.3 * (u1 - u0), u0 + 0.45 * (u1 - u0)), (9.0, 18.0), 24)
    pts = fs.surface.evaluate(outline[:, 0], outline[:, 1])
    seam = np.hypot(pts[:, 0] - 15.0, pts[:, 1])
    want = np.minimum(np.minimum(pts[:, 2] - 2.0, 30.0 - pts[:, 2]), seam).min()
    assert brep.code_clearance(fs, outline) == pytest.approx(want, abs=1e-6)
    assert want == pytest.approx(9.0)
    # across the seam's side of the domain: outside it
    assert brep.code_clearance(fs, brep.rectangle_outline((u0 - 0.1, u0 + 0.5), (9.0, 18.0))) < 0


# ---------------------------------------------------------------- replacing

def five_patches(s: BSplineSurface, fr=(0.3, 0.6, 0.35, 0.65), depth=0.5):
    """The embedding's split of s (left, bottom, middle, top, right) with the
    middle refined and its interior control points pushed in by depth."""
    (u0, u1), (v0, v1) = s.domain
    ua, uf = u0 + (u1 - u0) * fr[0], u0 + (u1 - u0) * fr[1]
    vg, vl = v0 + (v1 - v0) * fr[2], v0 + (v1 - v0) * fr[3]
    strips = s.split(u=(ua, uf))
    left, strip, right = strips[0][0], strips[1][0], strips[2][0]
    bottom, mid, top = strip.split(v=(vg, vl))[0]
    ref = mid.insert_knots(np.linspace(ua, uf, 8)[1:-1], np.linspace(vg, vl, 8)[1:-1])
    p, q = ref.degree
    nu, nv = ref.shape
    gu, gv = greville(ref.knots_u, p), greville(ref.knots_v, q)
    n = s.normals(np.repeat(gu, nv), np.tile(gv, nu)).reshape(nu, nv, 3)
    inner = np.zeros((nu, nv), bool)
    inner[p:nu - p, q:nv - q] = True            # the border rows stay: the boundary is kept
    pts = ref.control_points.copy()
    pts[inner] -= depth * n[inner]
    return [left, bottom, ref.with_control_points(pts), top, right], ref, ((ua, uf), (vg, vl))


CASES = {   # part, the face to groove
    "plane": ("filleted_plate", lambda p: face_of(p, "Plane", lambda f: normal_z(f) > 0.5)),
    "bspline": ("lofted_top", lambda p: face_of(p, "BSplineSurface", lambda f: normal_z(f) > 0.5)),
    "cylinder": ("bottle", lambda p: face_of(p, "CylindricalSurface",
                                             lambda f: f.surface.domain[1][1] > 20)),
}


@pytest.mark.parametrize("case", CASES)
def test_a_grooved_patch_goes_back_into_the_solid(read, tmp_path, case):
    name, which = CASES[case]
    part = read(name)
    index = which(part)
    fs = brep.face_surface(part.faces[index])
    patches, ungrooved, cuts = five_patches(fs.surface)
    result = brep.replace_face_surface(part, index, patches, cuts)
    assert brep.is_valid(result) and brep.is_closed(result)
    # the groove took what the patches say it took
    want = enclosed(patches[2]) - enclosed(ungrooved)
    got = brep.volume(result) - brep.volume(part.solid)
    assert want < -1.0 and got == pytest.approx(want, rel=1e-3)
    # everything else is the solid's own
    new_faces = list(shapes(result, TopAbs_FACE))
    assert len(new_faces) == len(part.faces) + 1
    for k, f in enumerate(part.faces):
        if k != index:
            assert any(f.IsSame(g) for g in new_faces), k
    for kind in (TopAbs_EDGE, TopAbs_VERTEX):
        new = list(shapes(result, kind))
        assert all(any(e.IsSame(n) for n in new) for e in shapes(part.solid, kind))
    # the rest of the grooved face keeps its surface, the very same one
    loc = TopLoc_Location()
    original = BRep_Tool.Surface_s(part.faces[index], loc)
    kept = [f for f in new_faces if BRep_Tool.Surface_s(TopoDS.Face(f), loc) is original]
    assert len(kept) == 1
    # STEP out and in again
    out = tmp_path / f"{name}-grooved.step"
    brep.write_step(result, out)
    again = brep.read_step(out)
    assert brep.is_valid(again.solid) and brep.is_closed(again.solid)
    assert brep.volume(again.solid) == pytest.approx(brep.volume(result), rel=1e-6)
    if case == "plane":
        # OCCT's cut through the grooved patch: a pocket 0.25 mm under the
        # top.  Its intersector drops a corner piece of this pocket (this
        # build); the section says so rather than closing the ring with a
        # chord.  The integration cuts the grooved patch with qr3d's own
        # B-spline slicer instead (section_polygons(exclude=, curves=)).
        top_z = fs.surface.evaluate([0.5 * sum(fs.surface.domain[0])],
                                    [0.5 * sum(fs.surface.domain[1])])[0, 2]
        try:
            sec = brep.section_polygons(result, top_z - 0.25)
        except RuntimeError as e:
            assert "does not close" in str(e)
        else:
            assert len(sec.geoms) == 1 and len(sec.geoms[0].interiors) == 1


def test_a_patch_that_does_not_fit_is_an_error(read):
    part = read("plate_with_hole")
    i, _, _ = brep.face_nearest(part, (30.0, 20.0, 8.0))
    fs = brep.face_surface(part.faces[i])
    # u 18..45 runs 1 mm into the hole (x 44..52)
    (u0, u1), _ = fs.surface.domain
    fr = ((18 - u0) / (u1 - u0), (45 - u0) / (u1 - u0), 0.3, 0.7)
    patches, _, cuts = five_patches(fs.surface, fr)
    with pytest.raises(QR3DError) as err:
        brep.replace_face_surface(part, i, patches, cuts)
    assert "does not fit in face:" in err.value.message and "by 1 mm" in err.value.message
    moved = patches[0].with_control_points(patches[0].control_points + [0, 0, 0.1])
    with pytest.raises(ValueError, match="patch 0 is 0.1 mm off"):
        brep.replace_face_surface(part, i, [moved] + patches[1:], cuts)


# ---------------------------------------------------------------- writing

def test_write_step_is_all_or_none(read, tmp_path):
    part = read("bottle")
    out = tmp_path / "bottle.step"
    brep.write_step(part.solid, out)
    assert out.read_bytes().startswith(b"ISO-10303-21;")
    assert brep.volume(brep.read_step(out).solid) == pytest.approx(brep.volume(part.solid),
                                                                  rel=1e-6)
    with pytest.raises(QR3DError):
        brep.write_step(part.solid, tmp_path / "no" / "such" / "folder.step")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bottle.step"]


# ---------------------------------------------------------------- slicing

def test_section_of_a_box_with_a_hole():
    solid = sp.box_with_hole((40.0, 30.0, 10.0), 5.0)
    exact = 40 * 30 - math.pi * 25
    sec = brep.section_polygons(solid, 5.0)
    assert len(sec.geoms) == 1 and len(sec.geoms[0].interiors) == 1
    hole = np.array(sec.geoms[0].interiors[0].coords)
    r = np.hypot(hole[:, 0] - 20, hole[:, 1] - 15)
    assert np.abs(r - 5).max() < 1e-9                     # vertices on the exact circle
    dth = np.abs(np.diff(np.unwrap(np.arctan2(hole[:, 1] - 15, hole[:, 0] - 20))))
    assert (5 * (1 - np.cos(dth / 2))).max() <= 1e-3 + 1e-12    # chords within 1 um
    inscribed = 40 * 30 - 0.5 * 25 * np.sin(dth).sum()
    assert sec.area == pytest.approx(inscribed, rel=1e-12)
    # the area is the exact one to 1e-6 once the chords are fine enough for it
    # (at 1 um a chord loses ~2/3 of its sagitta: 2e-5 of this section)
    assert brep.section_polygons(solid, 5.0, deflection=1e-5).area == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("z", [0.0, 4.0, 9.9])
def test_section_of_a_sphere_is_its_circle(z):
    sec = brep.section_polygons(sp.sphere(10.0), z)
    assert len(sec.geoms) == 1 and not sec.geoms[0].interiors
    pts = np.array(sec.geoms[0].exterior.coords)
    radius = math.sqrt(100 - z * z)
    assert np.abs(np.hypot(pts[:, 0], pts[:, 1]) - radius).max() < 1e-6
    dth = np.abs(np.diff(np.unwrap(np.arctan2(pts[:, 1], pts[:, 0]))))
    assert (radius * (1 - np.cos(dth / 2))).max() <= 1e-3 + 1e-12
    assert len(pts) > 10


def test_a_plane_that_misses_the_solid_cuts_nothing():
    assert brep.section_polygons(sp.sphere(10.0), 11.0).is_empty


def test_a_hole_inside_the_code_square_is_caught():
    """A hole wholly inside the outline touches none of its points: the
    boundary inside it counts, by how deep it reaches (2.5 - 2 cos 45)."""
    part = brep.BrepSolid.of(sp.plate_with_hole(hole_at=(30.0, 20.0), radius=2.0))
    i, _, (u, v) = brep.face_nearest(part, (20.0, 20.0, 8.0))
    around = brep.rectangle_outline((u + 7.5, u + 12.5), (v - 2.5, v + 2.5), 32)
    assert brep.code_clearance(part.faces[i], around) == pytest.approx(math.sqrt(2) - 2.5, abs=1e-3)  # sampled
    apart = brep.rectangle_outline((u - 10, u - 2), (v - 4, v + 4), 32)
    assert brep.code_clearance(part.faces[i], apart) == pytest.approx(10.0, abs=1e-6)   # 30 - 18 - 2


def test_planes_can_come_as_bicubics(read):
    part = read("plate_with_hole")
    i, _, _ = brep.face_nearest(part, (20.0, 20.0, 8.0))
    flat, cubic = brep.face_bspline(part.faces[i]), brep.face_bspline(part.faces[i], min_degree=3)
    assert flat.degree == (1, 1) and cubic.degree == (3, 3)
    uv = np.random.default_rng(1).uniform(0, 1, (50, 2)) * [60, 40]
    assert np.abs(flat.evaluate(uv[:, 0], uv[:, 1]) - cubic.evaluate(uv[:, 0], uv[:, 1])).max() < 1e-12


def test_a_face_cut_elsewhere_joins_the_section():
    """The hook for the grooved patch: a face left out of OCCT's cut, its
    section given as curves, joined end to end with the rest."""
    part = brep.BrepSolid.of(sp.box_with_hole((40.0, 30.0, 10.0), 5.0))
    hole = face_of(part, "CylindricalSurface")
    whole = brep.section_polygons(part, 5.0)
    t = np.linspace(0.0, math.pi, 400)          # the circle in two open halves
    halves = [np.column_stack([20 + 5 * np.cos(t + a), 15 + 5 * np.sin(t + a)]) for a in (0.0, math.pi)]
    joined = brep.section_polygons(part, 5.0, exclude=[hole], curves=[halves[0], halves[1][::-1]])
    assert len(joined.geoms) == 1 and len(joined.geoms[0].interiors) == 1
    assert joined.area == pytest.approx(whole.area, rel=3e-5)     # 1 um chords vs 400 a half
    assert joined.area == pytest.approx(40 * 30 - math.pi * 25, rel=1e-6)
    side = face_of(part, "Plane", lambda f: abs(normal_z(f)) < 0.5)
    with pytest.raises(RuntimeError, match="does not close"):
        brep.section_polygons(part, 5.0, exclude=[side])
