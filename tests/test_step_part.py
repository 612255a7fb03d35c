"""STEP parts end to end (issue 11): a CAD solid in, the code grooved into the
face the user points at, the same solid out as STEP, G-code and STL.

The parts are built in code with Open CASCADE (support.step_parts) and go
through the commands as a user runs them: `qr3d embed bracket.step --at X,Y,Z
--data ... -o out.step`, `qr3d check out.step`, `qr3d slice out.step`.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
from OCP.BRepExtrema import BRepExtrema_DistShapeShape
from OCP.gp import gp_Pnt
from OCP.TopAbs import TopAbs_SHELL
from OCP.TopExp import TopExp_Explorer
from support import step_parts as sp
from support.gcode_parser import parse_gcode
from support.step_parts import enclosed

from qr3d_slice import brep
from qr3d_slice.cli import main
from qr3d_slice.partfile import read_part

DATA = "SN-0001"

def _loft_top(x: float = 30.0, y: float = 20.0) -> tuple[float, float, float]:
    """The point of the lofted part's freeform top face over (x, y)."""
    top = next(f for f in brep.BrepSolid.of(sp.lofted_top()).faces
               if brep.face_surface(f).kind == "BSplineSurface")
    fs = brep.face_surface(top)
    u, v = fs.uv_of((x, y, 10.0))
    return tuple(float(c) for c in fs.surface.evaluate([u], [v])[0])


# part, where the code goes, options
CASES = {
    "plate": ("filleted_plate", (30.0, 20.0, 8.0), []),             # a plane trimmed by fillets
    "bottle": ("bottle", (0.0, 15.0, 16.0), ["--module-mm", "0.6"]),  # a cylinder
    "loft": ("lofted_top", _loft_top(), ["--module-mm", "0.8"]),      # a freeform B-spline
    "hole": ("plate_with_hole", (20.0, 20.0, 8.0), ["--module-mm", "0.6"]),  # beside a hole
}


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Each case's STEP file, embedded once through `qr3d embed`."""
    d = tmp_path_factory.mktemp("step-parts")
    out = {}
    for case, (name, at, opts) in CASES.items():
        src = sp.write(getattr(sp, name)(), d / f"{name}.step")
        dst = d / f"{case}.qr.step"
        assert main(["embed", str(src), "--at", ",".join(map(str, at)), "--data", DATA,
                     "-o", str(dst), *opts]) == 0
        out[case] = (src, dst)
    return out


def _distance(shape, point) -> float:
    """The distance from point to a face, or to a solid's boundary (its
    shell: a solid itself is at distance 0 from every point inside it)."""
    ex = TopExp_Explorer(shape, TopAbs_SHELL)
    target = ex.Current() if ex.More() else shape
    dss = BRepExtrema_DistShapeShape(BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, point))).Vertex(),
                                     target)
    return dss.Value()


@pytest.mark.parametrize("case", CASES)
def test_the_embedded_step_is_the_solid_minus_its_grooves(made, case):
    src, dst = made[case]
    before, after = brep.read_step(src), brep.read_step(dst)
    assert brep.is_valid(after.solid) and brep.is_closed(after.solid)
    part = read_part_of(dst)
    grooved = part.solid.grooved
    assert part.qr.embedded is not None and part.qr.surface == f"face:{grooved}"
    # the volume the grooves took: the grooved patch against the face's own
    # surface over the same parameters
    patch = part.surfaces[part.qr.surface]
    (ua, uf), (vg, vl) = patch.domain
    code_face = grooved - 1                           # the rest of the old face keeps its index
    orig = brep.face_bspline(before.faces[code_face], min_degree=3)
    middle = orig.split(u=[ua, uf], v=[vg, vl])[1][1]
    want = enclosed(patch) - enclosed(middle)
    got = brep.volume(after.solid) - brep.volume(before.solid)
    assert want < -1.0 and got == pytest.approx(want, rel=1e-4)
    # away from the code, the solid is the original: points of every face but
    # the code's (a mesh of the original: no grooves to mesh) lie on the new
    # solid's boundary within 1 um
    v, f, src_face = brep.triangles(before, 0.5)
    rng = np.random.default_rng(3)
    away = np.unique(f[src_face != code_face].ravel())
    for p in v[rng.choice(away, 60, replace=False)]:
        assert _distance(after.solid, p) <= 1e-3
    # ... and so do points of the code's face outside the grooved patch
    (a0, a1), (b0, b1) = orig.domain
    uu, vv = rng.uniform(a0, a1, 400), rng.uniform(b0, b1, 400)
    keep = ~((uu >= ua) & (uu <= uf) & (vv >= vg) & (vv <= vl))
    face = before.faces[code_face]
    outside = [p for p in orig.evaluate(uu[keep], vv[keep])[:60] if _distance(face, p) <= 1e-9]
    assert len(outside) >= 10                                # inside the face's trims
    for p in outside:
        assert _distance(after.solid, p) <= 1e-3
    # and the grooves are where the code is: points of the grooved patch lie
    # deeper than a module below the original face
    u = rng.uniform(ua, uf, 200)
    w = rng.uniform(vg, vl, 200)
    depth = max(_distance(before.solid, p) for p in patch.evaluate(u, w))
    assert depth > part.qr.embedded.module_mm


def read_part_of(step_path):
    """A bare STEP file as the commands read it (its code from the header)."""
    import argparse

    from qr3d_slice.commands.common import load_part
    ns = argparse.Namespace(part=str(step_path), sets=[], data=None, at=None, surface=None,
                            module_mm=None, ecc=None, rotate_deg=None, ob_lim=None, profile=None)
    return load_part(ns)


@pytest.mark.parametrize("case", CASES)
def test_check_reads_the_code_of_the_embedded_step(made, case, capsys):
    _, dst = made[case]
    assert main(["check", str(dst)]) == 0
    assert f"read '{DATA}'" in capsys.readouterr().out


def test_slice_cuts_the_brep_and_the_roads_show_the_code(made, tmp_path, capsys):
    _, dst = made["plate"]
    gcode = tmp_path / "plate.gcode"
    assert main(["slice", str(dst), "-o", str(gcode)]) == 0
    prog = parse_gcode(gcode.read_text())
    z = prog.layer_z()
    tops = sorted(z[n] for n in z if n >= 0)
    assert tops[-1] - tops[0] == pytest.approx(8.0 - 0.14, abs=0.15)    # the plate is 8 mm
    capsys.readouterr()
    # the code as the printed roads make it, decoded
    assert main(["check", str(dst), "--from-gcode", str(gcode)]) == 0
    assert f"read '{DATA}'" in capsys.readouterr().out


def test_layer_contours_lie_on_the_exact_brep(made):
    """Vertices of a layer through the grooves are on the B-rep (the grooved
    face cut by qr3d's own slicer, the rest by Open CASCADE), within 1 um."""
    from qr3d_slice.slicer.brep_slicing import BrepSlicer, grooved_patch
    _, dst = made["plate"]
    part = read_part_of(dst)
    sl = BrepSlicer(part.solid, grooved_patch(part), 1e-3)
    z = 8.0 - 0.6 * part.qr.embedded.module_mm
    region = sl.sections([z])[0]
    rings = [np.asarray(r.coords) for p in region.geoms for r in (p.exterior, *p.interiors)]
    assert len(rings) > 10                      # the outline and the grooves' holes
    pts = np.concatenate(rings)
    for p in pts[np.random.default_rng(5).choice(len(pts), 80, replace=False)]:
        assert _distance(part.solid.brep.solid, (p[0], p[1], z)) <= 1e-6


def test_a_part_file_with_step_is_written_beside_its_step(made, tmp_path, capsys):
    src, _ = made["plate"]
    part = tmp_path / "bracket.json"
    (tmp_path / "bracket.step").write_bytes(src.read_bytes())
    part.write_text(json.dumps({"format": "qr3d-part/1", "name": "bracket", "units": "mm",
                                "step": "bracket.step", "profile": "zortrax-m200-abs",
                                "qr": {"data": DATA, "at": {"point": [30, 20, 8]}}}))
    out = tmp_path / "out" / "bracket.qr.json"
    out.parent.mkdir()
    assert main(["embed", str(part), "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["step"] == "bracket.qr.step" and "surfaces" not in doc
    assert (out.parent / "bracket.qr.step").is_file()
    again = read_part(out)
    assert again.qr.embedded is not None and again.solid.grooved is not None
    capsys.readouterr()
    assert main(["check", str(out)]) == 0


def test_a_code_on_a_knot_of_a_whole_cylinder(tmp_path):
    """A rod lying on the bed, the code on its side at a third of a turn: Open
    CASCADE's B-spline of a whole cylinder has triple knots every 120 degrees, and
    the code's centre line fell on one (internal error: Geom_BSplineSurface: # U
    Poles and degree mismatch)."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir
    rod = sp._solid(BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(0, 0, 20), gp_Dir(1, 0, 0)),
                                              20.0, 60.0).Shape())
    src = sp.write(rod, tmp_path / "rod.step")
    out = tmp_path / "rod.qr.step"
    at = f"30,{20 * np.sin(2 * np.pi / 3)},{20 + 20 * np.cos(2 * np.pi / 3)}"
    assert main(["embed", str(src), "--at", at, "--data", DATA, "-o", str(out)]) == 0
    part = read_part_of(out)
    solid = part.solid.brep.solid
    assert brep.is_valid(solid) and brep.is_closed(solid)
    assert part.qr.embedded.global_offsets >= 1 and brep.volume(solid) < brep.volume(rod)


def test_a_code_on_the_side_of_a_lying_rod_slices(tmp_path):
    """The rod's code on its side: its grooved patch's contours run along the
    patch's v, and every layer ended in 'internal error: the section at z = 6.15
    does not close' (the open pieces came out with x and y swapped)."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir
    from support.batch_parts import set_args
    rod = sp._solid(BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(0, 0, 20), gp_Dir(1, 0, 0)),
                                              20.0, 60.0).Shape())
    src = sp.write(rod, tmp_path / "rod.step")
    gcode = tmp_path / "rod.gcode"
    assert main(["slice", str(src), "--at", "30,20,20", "--data", DATA, "-o", str(gcode),
                 *set_args()]) == 0
    prog = parse_gcode(gcode.read_text())
    walls = [s for s in prog.segments if s.type and s.type.startswith("WALL")]
    xs = [x for s in walls for x in (s.x0, s.x1)]
    assert max(xs) - min(xs) == pytest.approx(60.0, abs=0.5)       # the rod's length, printed
    assert len(prog.layers) == pytest.approx(40.0 / 0.29, abs=2)


def test_a_code_across_a_cylinders_seam_is_a_clear_error(tmp_path, capsys):
    """The same rod's seam runs along its top, where a code on a lying rod goes:
    the code would straddle both ends of the face's parameters.  That is said as
    such, with how far to move it (it said "too distorted: knot lines would
    cross"), and nothing is written."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir
    rod = sp._solid(BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(0, 0, 20), gp_Dir(1, 0, 0)),
                                              20.0, 60.0).Shape())
    src = sp.write(rod, tmp_path / "rod.step")
    assert main(["embed", str(src), "--at", "30,0,40", "--data", DATA, "-o",
                 str(tmp_path / "rod-qr.json")]) == 2
    err = capsys.readouterr().err
    assert (f"{src}: qr.at: the code with its buffer and transient zones crosses the seam of "
            "face:0, the edge where that closed face meets itself, 0.0 mm from the code's "
            "centre") in err and "away from the seam" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rod.step"]


@pytest.mark.parametrize("name,at", [("cone", "0,30,15"), ("torus", "0,30,20")])
def test_a_code_on_a_whole_turn_of_a_cone_or_a_torus(tmp_path, name, at):
    """A whole turn's bounds come out a rounding off the period: the cone's
    conversion made a B-spline without poles and the torus's raised (internal
    errors: NCollection_Array1::Value, Convert_TorusToBSplineSurface)."""
    solid = getattr(sp, name)()
    src = sp.write(solid, tmp_path / f"{name}.step")
    out = tmp_path / f"{name}.qr.step"
    assert main(["embed", str(src), "--at", at, "--data", DATA, "--module-mm", "0.5",
                 "-o", str(out)]) == 0
    part = read_part_of(out)
    grooved = part.solid.brep.solid
    assert brep.is_valid(grooved) and brep.is_closed(grooved)
    assert brep.volume(grooved) < brep.volume(solid)


def test_a_code_on_a_half_cylinder(tmp_path):
    """A half-round face (a D-shaft, a slot's end): the embedding ended in
    'replacing face:0 did not give a valid closed solid' (test_brep has why)."""
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    half = sp._solid(BRepPrimAPI_MakeCylinder(20.0, 60.0, np.pi).Shape())
    src = sp.write(half, tmp_path / "half.step")
    out = tmp_path / "half.qr.step"
    assert main(["embed", str(src), "--at", "0,20,30", "--data", DATA, "-o", str(out)]) == 0
    grooved = read_part_of(out).solid.brep.solid
    assert brep.is_valid(grooved) and brep.volume(grooved) < brep.volume(half)


def test_a_file_in_inches_embeds_in_mm(tmp_path, capsys):
    src = sp.write(sp.filleted_plate(), tmp_path / "inch.step", unit="INCH")
    dst = tmp_path / "inch.qr.step"
    assert main(["embed", str(src), "--at", "30,20,8", "--data", DATA, "-o", str(dst)]) == 0
    lo, hi = brep.bounds(brep.read_step(dst))
    assert hi - lo == pytest.approx([60.0, 40.0, 8.0], abs=1e-4)


def test_export_writes_the_embedded_step_as_stl(made, tmp_path):
    import trimesh
    _, dst = made["plate"]
    stl = tmp_path / "plate.stl"
    assert main(["export", str(dst), "-o", str(stl), "--tol", "0.1"]) == 0
    mesh = trimesh.load(stl)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(brep.volume(brep.read_step(dst).solid), rel=5e-3)


# ---------------------------------------------------------------- bad input

@pytest.fixture(scope="module")
def bad_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    sp.write(sp.plate_with_hole(), d / "hole.step")
    sp.write(sp.bottle(), d / "bottle.step")
    sp.write(sp.sphere(30.0), d / "ball.step")
    return d


@pytest.mark.parametrize("name,args,says", [
    ("hole", ["--at", "30,20,20", "--data", DATA],
     "qr.at.point: the point is 12 mm from the nearest face"),
    ("hole", ["--at", "30,20,8", "--data", DATA], "does not fit in face:"),   # over the hole
    ("hole", ["--at", "30,20,8", "--data", DATA, "--surface", "face:99"], "no face 99"),
    ("hole", ["--at", "30,20,8"], "--at needs --data"),
    ("hole", ["--data", DATA], "--data needs --at"),
    # 25 mm of code on the neck, 10 mm tall and 7 mm in radius: too small and too curved
    ("bottle", ["--at", "0,7,45", "--data", DATA], "beyond the surface's edge"),
    # the top of a ball: a cap's code is re-netted around its pole, not cut into a face
    # (it said "crosses the face's boundary by 679 mm")
    ("ball", ["--at", "0,0,30", "--data", DATA], "qr.at: the code is at a pole of face:0, a "
     "point where its parameter lines meet (as at the top of a sphere), 0.0 mm from the "
     "code's centre: qr3d grooves a STEP face's code only away from its poles"),
])
def test_bad_step_input_is_a_clear_error_and_writes_nothing(bad_dir, tmp_path, capsys, name,
                                                             args, says):
    src, out = bad_dir / f"{name}.step", tmp_path / "x.step"
    assert main(["embed", str(src), *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err and str(src) in err
    assert not out.exists()


def test_step_options_on_a_part_file_are_an_error(tmp_path, capsys):
    from support.parts import tag_doc, write_doc
    part = write_doc(tag_doc(), tmp_path / "tag.json")
    assert main(["validate", str(part), "--data", DATA]) == 2
    assert "--data applies to a bare STEP file" in capsys.readouterr().err


def test_a_file_that_is_not_step_is_an_error(tmp_path, capsys):
    bad = tmp_path / "bad.step"
    bad.write_text("solid x\nendsolid x\n")
    assert main(["slice", str(bad), "-o", str(tmp_path / "x.gcode")]) == 2
    assert "is not a STEP file" in capsys.readouterr().err
    assert not (tmp_path / "x.gcode").exists()


def test_validate_says_what_a_bare_step_file_is(tmp_path, capsys):
    """No empty 'surfaces:' heading for a STEP part without a code, and one face
    is 'one face'."""
    src = sp.write(sp.torus(), tmp_path / "ring.step")
    assert main(["validate", str(src)]) == 0
    out = capsys.readouterr().out
    assert "solid: STEP ring.step: one closed solid of 1 face\n" in out
    assert "surfaces:" not in out and out.endswith("ok\n")
