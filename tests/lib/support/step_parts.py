"""STEP parts built in code for the B-rep tests: solids made with Open
CASCADE's modelling algorithms, and a writer that puts them in a STEP file
(in mm or another unit, in any of the three schemas) at a tmp path.

Every part is in mm; its faces are of the kinds a CAD system writes: planes,
cylinders, cones, spheres, tori, surfaces of revolution and extrusion,
B-splines.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.polynomial.legendre import leggauss
from OCP.BRep import BRep_Tool
from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakeWire,
)
from OCP.BRepFilletAPI import BRepFilletAPI_MakeFillet
from OCP.BRepOffsetAPI import BRepOffsetAPI_ThruSections
from OCP.BRepPrimAPI import (
    BRepPrimAPI_MakeBox,
    BRepPrimAPI_MakeCone,
    BRepPrimAPI_MakeCylinder,
    BRepPrimAPI_MakePrism,
    BRepPrimAPI_MakeRevol,
    BRepPrimAPI_MakeSphere,
    BRepPrimAPI_MakeTorus,
)
from OCP.collections import Array1_double, Array1_gp_Pnt, Array1_int
from OCP.GC import GC_MakeArcOfCircle
from OCP.Geom import Geom_BSplineCurve
from OCP.gp import gp_Ax1, gp_Ax2, gp_Dir, gp_Pnt, gp_Vec
from OCP.Interface import Interface_Static
from OCP.STEPControl import STEPControl_AsIs, STEPControl_Controller, STEPControl_Writer
from OCP.TopAbs import TopAbs_EDGE, TopAbs_SOLID
from OCP.TopExp import TopExp_Explorer
from OCP.TopoDS import TopoDS, TopoDS_Solid

from qr3d_slice.brep import quiet_occt
from qr3d_slice.bspline import BSplineSurface


def _solid(shape) -> TopoDS_Solid:
    ex = TopExp_Explorer(shape, TopAbs_SOLID)
    solid = TopoDS.Solid(ex.Current())
    ex.Next()
    assert not ex.More(), "one solid"
    return solid


def bspline_curve(points, degree: int = 3) -> Geom_BSplineCurve:
    """The clamped uniform B-spline with these control points."""
    pts = np.asarray(points, float)
    n = len(pts)
    poles = Array1_gp_Pnt(1, n)
    for i, p in enumerate(pts):
        poles.SetValue(i + 1, gp_Pnt(*p))
    inner = n - degree - 1
    knots = np.linspace(0.0, 1.0, inner + 2)
    k = Array1_double(1, len(knots))
    m = Array1_int(1, len(knots))
    for i, t in enumerate(knots):
        k.SetValue(i + 1, float(t))
        m.SetValue(i + 1, degree + 1 if i in (0, len(knots) - 1) else 1)
    return Geom_BSplineCurve(poles, k, m, degree)


def _edge(curve):
    return BRepBuilderAPI_MakeEdge(curve).Edge()


def _segment(a, b):
    return BRepBuilderAPI_MakeEdge(gp_Pnt(*a), gp_Pnt(*b)).Edge()


def _wire(edges):
    mk = BRepBuilderAPI_MakeWire()
    for e in edges:
        mk.Add(e)
    return mk.Wire()


# ------------------------------------------------------------------ parts

def plate(size=(60.0, 40.0, 8.0)) -> TopoDS_Solid:
    return _solid(BRepPrimAPI_MakeBox(*size).Shape())


def filleted_plate(size=(60.0, 40.0, 8.0), radius: float = 2.0) -> TopoDS_Solid:
    """A box with its four top edges rounded: the top face is a plane trimmed
    by the fillets' tangent lines."""
    box = BRepPrimAPI_MakeBox(*size).Shape()
    mk = BRepFilletAPI_MakeFillet(box)
    ex = TopExp_Explorer(box, TopAbs_EDGE)
    while ex.More():
        e = TopoDS.Edge(ex.Current())
        c = BRep_Tool.Curve_s(e, 0.0, 1.0)
        a, b = BRep_Tool.Pnt_s(_vertex(e, 0)), BRep_Tool.Pnt_s(_vertex(e, 1))
        if abs(a.Z() - size[2]) < 1e-9 and abs(b.Z() - size[2]) < 1e-9 and c is not None:
            mk.Add(radius, e)
        ex.Next()
    return _solid(mk.Shape())


def _vertex(edge, end: int):
    from OCP.TopExp import TopExp
    return TopExp.FirstVertex_s(edge) if end == 0 else TopExp.LastVertex_s(edge)


def plate_with_hole(size=(60.0, 40.0, 8.0), hole_at=(48.0, 20.0), radius: float = 4.0):
    """A plate with a round hole through it, beside where a code at the
    plate's left half would go."""
    box = BRepPrimAPI_MakeBox(*size).Shape()
    cyl = BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(hole_at[0], hole_at[1], -1.0), gp_Dir(0, 0, 1)),
                                   radius, size[2] + 2.0).Shape()
    return _solid(BRepAlgoAPI_Cut(box, cyl).Shape())


def sphere(radius: float = 10.0, centre=(0.0, 0.0, 0.0)) -> TopoDS_Solid:
    return _solid(BRepPrimAPI_MakeSphere(gp_Pnt(*centre), radius).Shape())


def cone(r_bottom: float = 40.0, r_top: float = 20.0, height: float = 30.0) -> TopoDS_Solid:
    """A frustum standing on the bed: its side is a whole turn of a cone."""
    return _solid(BRepPrimAPI_MakeCone(gp_Ax2(gp_Pnt(0, 0, 0), gp_Dir(0, 0, 1)),
                                       r_bottom, r_top, height).Shape())


def torus(major: float = 30.0, minor: float = 10.0) -> TopoDS_Solid:
    """A ring lying on the bed: one face, closed in both directions."""
    return _solid(BRepPrimAPI_MakeTorus(gp_Ax2(gp_Pnt(0, 0, minor), gp_Dir(0, 0, 1)),
                                        major, minor).Shape())


def bottle() -> TopoDS_Solid:
    """A revolved bottle: a profile of lines, a B-spline shoulder and an arc
    turned about z.  Faces: planes (bottom, top), a cone (the bottom
    chamfer), cylinders (body, neck), a surface of revolution (the
    shoulder) and a torus (the lip)."""
    shoulder = bspline_curve([(15, 0, 30), (15, 0, 36), (10, 0, 39), (7, 0, 42)])
    lip = GC_MakeArcOfCircle(gp_Pnt(7, 0, 48), gp_Pnt(5 + 2 * math.cos(math.pi / 4), 0,
                                                       48 + 2 * math.sin(math.pi / 4)),
                             gp_Pnt(5, 0, 50)).Value()
    edges = [_segment((0, 0, 0), (13, 0, 0)), _segment((13, 0, 0), (15, 0, 2)),
             _segment((15, 0, 2), (15, 0, 30)), _edge(shoulder),
             _segment((7, 0, 42), (7, 0, 48)), _edge(lip),
             _segment((5, 0, 50), (0, 0, 50)), _segment((0, 0, 50), (0, 0, 0))]
    face = BRepBuilderAPI_MakeFace(_wire(edges), True).Face()
    return _solid(BRepPrimAPI_MakeRevol(face, gp_Ax1(gp_Pnt(0, 0, 0), gp_Dir(0, 0, 1)),
                                        2 * math.pi).Shape())


def lofted_top(width: float = 60.0, depth: float = 40.0) -> TopoDS_Solid:
    """A block whose top is a freeform B-spline face lofted through wavy
    section curves; the sides and bottom close it (ThruSections with caps)."""
    sections = []
    for k, y in enumerate(np.linspace(0.0, depth, 4)):
        amp = 1.5 + 0.5 * k
        xs = np.linspace(width, 0.0, 6)
        top = [(x, y, 10.0 + amp * math.sin(2 * math.pi * x / width + 0.4 * k)) for x in xs]
        curve = bspline_curve(top)
        z_right, z_left = top[0][2], top[-1][2]
        edges = [_segment((0, y, 0), (width, y, 0)), _segment((width, y, 0), (width, y, z_right)),
                 _edge(curve), _segment((0, y, z_left), (0, y, 0))]
        sections.append(_wire(edges))
    mk = BRepOffsetAPI_ThruSections(True, False, 1e-6)
    for w in sections:
        mk.AddWire(w)
    mk.CheckCompatibility(False)
    mk.Build()
    return _solid(mk.Shape())


def extruded_profile(height: float = 12.0) -> TopoDS_Solid:
    """A prism over a profile with a B-spline side: that side is a surface
    of linear extrusion."""
    curve = bspline_curve([(30, 0, 0), (38, 8, 0), (34, 18, 0), (30, 25, 0)])
    edges = [_segment((0, 0, 0), (30, 0, 0)), _edge(curve),
             _segment((30, 25, 0), (0, 25, 0)), _segment((0, 25, 0), (0, 0, 0))]
    face = BRepBuilderAPI_MakeFace(_wire(edges), True).Face()
    return _solid(BRepPrimAPI_MakePrism(face, gp_Vec(0, 0, height)).Shape())


def box_with_hole(size=(40.0, 30.0, 10.0), radius: float = 5.0):
    """A box with a vertical cylindrical hole at its centre (section tests)."""
    return plate_with_hole(size, (size[0] / 2, size[1] / 2), radius)


# ------------------------------------------------------------------ volumes

def enclosed(s: BSplineSurface) -> float:
    """(1/3) of the integral of r . (r_u x r_v) over s (Gauss per knot span):
    the patch's share of the volume of a closed surface it is part of."""
    x, w = leggauss(8)

    def nodes(knots, p):
        br = np.unique(knots[p:len(knots) - p])
        a, b = br[:-1, None], br[1:, None]
        return ((a + b) / 2 + (b - a) / 2 * x).ravel(), ((b - a) / 2 * w).ravel()

    (uu, wu), (vv, wv) = nodes(s.knots_u, s.degree[0]), nodes(s.knots_v, s.degree[1])
    d = s.grid_derivatives(uu, vv, 1)
    f = np.einsum("ijk,ijk->ij", d[:, :, 0, 0], np.cross(d[:, :, 1, 0], d[:, :, 0, 1]))
    return float((wu[:, None] * wv[None, :] * f).sum() / 3)


# ------------------------------------------------------------------ writing

def write(solid, path: str | Path, unit: str = "MM", schema: str = "AP214IS") -> Path:
    """Write solid to a STEP file in the given unit (OCCT's names: MM, INCH,
    M, ...) and schema (AP203, AP214IS, AP242DIS); the shape is in mm."""
    STEPControl_Controller.Init_s()          # defines the write.step.* statics
    old_unit = Interface_Static.CVal_s("write.step.unit")
    old_schema = Interface_Static.CVal_s("write.step.schema")
    try:
        assert Interface_Static.SetCVal_s("write.step.unit", unit)
        assert Interface_Static.SetCVal_s("write.step.schema", schema)
        Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
        with quiet_occt():
            w = STEPControl_Writer()
            w.Transfer(solid, STEPControl_AsIs)
            w.Write(str(path))
    finally:
        Interface_Static.SetCVal_s("write.step.unit", old_unit or "MM")
        Interface_Static.SetCVal_s("write.step.schema", old_schema or "AP214IS")
    return Path(path)


PARTS = {
    "filleted_plate": filleted_plate,
    "plate_with_hole": plate_with_hole,
    "bottle": bottle,
    "lofted_top": lofted_top,
    "extruded_profile": extruded_profile,
    "sphere": sphere,
}
