"""The Open CASCADE core for STEP parts: one closed solid in, one out.

A small typed layer over OCP (Open CASCADE's Python bindings): read a STEP
file into a `BrepSolid` (lengths in mm), find the face a point is on, give a
face's surface as our exact `BSplineSurface`, say how far a code's outline
stays inside a trimmed face, put an embedding's grooved patch back into the
solid, write STEP, and cut the exact B-rep into layer polygons.  Everything
else of qr3d sees only numpy, `BSplineSurface` and shapely; OCP stays here.
docs/step.md says why each piece is done as it is.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from OCP.APIHeaderSection import APIHeaderSection_MakeHeader
from OCP.Bnd import Bnd_Box
from OCP.BRep import BRep_Builder, BRep_Tool
from OCP.BRepAdaptor import BRepAdaptor_Curve
from OCP.BRepAlgoAPI import BRepAlgoAPI_Section
from OCP.BRepBndLib import BRepBndLib
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeVertex
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.BRepExtrema import BRepExtrema_DistShapeShape, BRepExtrema_SupportType
from OCP.BRepGProp import BRepGProp
from OCP.BRepLib import BRepLib
from OCP.BRepTools import BRepTools
from OCP.collections import Array1_double, Array1_int, Array2_double, Array2_gp_Pnt
from OCP.GCPnts import GCPnts_QuasiUniformDeflection, GCPnts_TangentialDeflection
from OCP.Geom import Geom_BSplineSurface, Geom_RectangularTrimmedSurface
from OCP.Geom2d import Geom2d_Line
from OCP.GeomAbs import GeomAbs_C0
from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
from OCP.GeomConvert import GeomConvert
from OCP.gp import gp_Dir, gp_Dir2d, gp_Pln, gp_Pnt, gp_Pnt2d
from OCP.GProp import GProp_GProps
from OCP.IFSelect import IFSelect_ReturnStatus
from OCP.Interface import Interface_Static
from OCP.IntTools import IntTools_FClass2d
from OCP.Message import Message
from OCP.ShapeAnalysis import ShapeAnalysis_FreeBounds, ShapeAnalysis_Surface
from OCP.ShapeFix import ShapeFix_Edge
from OCP.StepBasic import (
    StepBasic_ConversionBasedUnit,
    StepBasic_SiUnit,
    StepBasic_SiUnitName,
)
from OCP.STEPConstruct import STEPConstruct_UnitContext
from OCP.STEPControl import (
    STEPControl_AsIs,
    STEPControl_Controller,
    STEPControl_Reader,
    STEPControl_Writer,
)
from OCP.StepRepr import StepRepr_GlobalUnitAssignedContext
from OCP.TCollection import TCollection_HAsciiString
from OCP.TopAbs import (
    TopAbs_EDGE,
    TopAbs_FACE,
    TopAbs_FORWARD,
    TopAbs_IN,
    TopAbs_OUT,
    TopAbs_REVERSED,
    TopAbs_SHELL,
    TopAbs_SOLID,
)
from OCP.TopExp import TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import (
    TopoDS,
    TopoDS_Compound,
    TopoDS_Face,
    TopoDS_Iterator,
    TopoDS_Solid,
    TopoDS_Wire,
)

from .atomic import atomic_write
from .bspline import BSplineSurface
from .errors import QR3DError

TOL = 1e-7          # Open CASCADE's Precision::Confusion: edges, vertices, new faces (mm)
STEP = "step"       # the part file's field every bad STEP file is reported under


@contextmanager
def quiet_occt():
    """Keep Open CASCADE's console reports (transfer statistics, parser
    complaints) off stdout for the block: a command may be writing G-code
    there.  qr3d says what is wrong in its own words."""
    messenger = Message.DefaultMessenger_s()
    printers = list(messenger.Printers())
    for p in printers:
        messenger.RemovePrinter(p)
    try:
        yield
    finally:
        for p in printers:
            messenger.AddPrinter(p)


def _iterate(shape, kind):
    ex = TopExp_Explorer(shape, kind)
    while ex.More():
        yield ex.Current()
        ex.Next()


def _children(shape):
    it = TopoDS_Iterator(shape)          # cumulated orientation and location
    while it.More():
        yield it.Value()
        it.Next()


def volume(shape, eps: float | None = 1e-12) -> float:
    """Volume in mm^3 by Gauss integration on the exact faces: adaptive to
    the relative error eps per face (1e-9 still leaves ~1e-5 of a groove's
    volume on a cylinder), or OCCT's fixed rule with eps=None."""
    props = GProp_GProps()
    if eps is None:
        BRepGProp.VolumeProperties_s(shape, props)
    else:
        BRepGProp.VolumeProperties_s(shape, props, eps)
    return props.Mass()


def is_valid(shape) -> bool:
    return BRepCheck_Analyzer(shape).IsValid()


def free_edges(shape) -> int:
    """Edges bounding only one face (0 for a closed shell; seams and
    degenerate edges do not count)."""
    fb = ShapeAnalysis_FreeBounds(shape, TOL, False, False)
    return sum(1 for _ in _iterate(fb.GetOpenWires(), TopAbs_EDGE)) + \
        sum(1 for _ in _iterate(fb.GetClosedWires(), TopAbs_EDGE))


def is_closed(solid) -> bool:
    """Every shell of the solid is closed."""
    return all(BRep_Tool.IsClosed_s(s) for s in _iterate(solid, TopAbs_SHELL))


def bounds(solid) -> tuple[np.ndarray, np.ndarray]:
    """The solid's bounding box (lo, hi), tight on the exact faces (not the
    control points'), in mm."""
    shape = solid.solid if isinstance(solid, BrepSolid) else solid
    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(shape, box, False, False)
    return np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())


def triangles(solid, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, triangles, face of each triangle): Open CASCADE's mesh of the
    B-rep, chords within tol mm of the faces, triangles counter-clockwise
    seen from outside.  Neighbouring faces share their edges' points, so the
    caller welds coincident vertices into a closed mesh."""
    from OCP.BRepMesh import BRepMesh_IncrementalMesh

    part = BrepSolid.of(solid)
    BRepMesh_IncrementalMesh(part.solid, float(tol), False, 0.35, False)
    verts, tris, src, base = [], [], [], 0
    for k, face in enumerate(part.faces):
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None:
            raise RuntimeError(f"Open CASCADE could not mesh face:{k}")
        trsf = loc.Transformation()
        nodes = np.array([tri.Node(i).Transformed(trsf).Coord() for i in range(1, tri.NbNodes() + 1)])
        t = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)], np.int64) - 1
        if face.Orientation() == TopAbs_REVERSED:
            t = t[:, ::-1]
        verts.append(nodes)
        tris.append(t + base)
        src.append(np.full(len(t), k))
        base += len(nodes)
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(src)


def face_index(solid, geom) -> int:
    """The index of the face whose surface is the Geom surface `geom` itself."""
    part = BrepSolid.of(solid)
    for k, f in enumerate(part.faces):
        if BRep_Tool.Surface_s(f, TopLoc_Location()) is geom:
            return k
    raise ValueError("no face of the solid lies on that surface")


# ---------------------------------------------------------------- reading

@dataclass(frozen=True, eq=False)
class BrepSolid:
    """One closed solid, its faces in TopExp_Explorer order (the part
    format's ``face:N``), and the file it came from (for messages)."""

    solid: TopoDS_Solid
    faces: tuple[TopoDS_Face, ...]
    file: str | None = None
    unit: str = "millimetre"     # the file's own length unit, as it names it
    unit_mm: float = 1.0         # ... and its length in mm

    @classmethod
    def of(cls, solid, file: str | None = None, **kw) -> BrepSolid:
        """A BrepSolid as it is, or one around a TopoDS_Solid."""
        if isinstance(solid, BrepSolid):
            return solid
        return cls(solid, tuple(TopoDS.Face(f) for f in _iterate(solid, TopAbs_FACE)), file, **kw)


def _step_fail(file, message: str) -> QR3DError:
    return QR3DError(str(file), STEP, message)


def _check_text(path: Path) -> None:
    """Not STEP, empty, truncated: told apart from the text before OCCT
    parses it (the parser's own message would say only "error")."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(256)
            f.seek(max(0, size - 512))
            tail = f.read()
    except IsADirectoryError:
        raise _step_fail(path, "is a folder, not a STEP file") from None
    except OSError as e:
        raise _step_fail(path, f"cannot read: {e.strerror or e}") from None
    if not head.strip():
        raise _step_fail(path, "is empty")
    if not head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"ISO-10303-21"):
        raise _step_fail(path, "is not a STEP file (it does not begin with ISO-10303-21;)")
    if b"END-ISO-10303-21" not in tail:
        raise _step_fail(path, "is truncated (it does not end with END-ISO-10303-21;)")


def _load_fails(reader) -> list[str]:
    """The parser's failures ("unresolved reference", "illegal type"):
    transferring such a model can crash OCCT, so none may be left."""
    out = []
    model = reader.StepModel()
    checks = reader.WS().ModelCheckList(False)
    checks.Start()
    while checks.More():
        ch = checks.Value()
        num = checks.Number()
        where = f" (entity {num} of {model.NbEntities()})" if num > 0 else ""
        out += [ch.CFail(i) + where for i in range(1, ch.NbFails() + 1)]
        checks.Next()
    return out


def _length_unit(reader, file) -> tuple[str, float]:
    """The file's length unit (name, mm) from its unit contexts; an error
    unless every context has one OCCT can convert."""
    found = []
    model = reader.StepModel()
    for i in range(1, model.NbEntities() + 1):
        ent = model.Value(i)
        if hasattr(ent, "GlobalUnitAssignedContext"):   # the usual complex entity
            ent = ent.GlobalUnitAssignedContext()
        if not isinstance(ent, StepRepr_GlobalUnitAssignedContext):
            continue
        units = ent.Units()
        names = []
        for j in range(units.Lower(), units.Upper() + 1):
            u = units.Value(j)
            if u is None or "LengthUnit" not in type(u).__name__:
                continue
            if isinstance(u, StepBasic_SiUnit):
                prefix = str(u.Prefix()).split("_sp")[-1].lower() if u.HasPrefix() else ""
                base = str(u.Name()).split("_sun")[-1].lower()
                if u.Name() != StepBasic_SiUnitName.StepBasic_sunMetre:
                    raise _step_fail(file, f"has an unknown length unit "
                                     f"({prefix}{base}: not a length)")
                names.append(prefix + "metre")
            elif isinstance(u, StepBasic_ConversionBasedUnit):
                names.append(u.Name().ToCString())
        ctx = STEPConstruct_UnitContext()
        status = ctx.ComputeFactors(ent)
        if not names or status != 0 or not ctx.LengthDone():
            raise _step_fail(file, "has an unknown length unit (its unit "
                             "context names no length unit Open CASCADE can convert)")
        found.append((names[0], ctx.LengthFactor()))
    if not found:
        raise _step_fail(file, "has an unknown length unit (it declares none)")
    return found[0]


def read_step(path: str | os.PathLike) -> BrepSolid:
    """Read a STEP file (AP203, AP214 or AP242) holding exactly one closed
    solid; lengths come out in mm whatever the file's unit.  Every bad file
    is a QR3DError naming the file, ``step`` and what is wrong."""
    path = Path(path)
    _check_text(path)
    STEPControl_Controller.Init_s()       # defines the xstep.* statics
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    with quiet_occt():
        reader = STEPControl_Reader()
        status = reader.ReadFile(str(path))
        if status != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise _step_fail(path, "is not a readable STEP file (Open CASCADE's parser "
                             "rejects it)")
        if reader.StepModel().NbEntities() == 0:
            raise _step_fail(path, "holds no data (its DATA section is empty)")
        fails = _load_fails(reader)
        if fails:
            more = f" (and {len(fails) - 1} more)" if len(fails) > 1 else ""
            raise _step_fail(path, f"is damaged: {fails[0]}{more}")
        unit, unit_mm = _length_unit(reader, path)
        reader.SetSystemLengthUnit(1.0)   # mm, whatever the statics say
        reader.TransferRoots()
        shape = reader.OneShape()
    solids = [] if shape.IsNull() else [TopoDS.Solid(s) for s in _iterate(shape, TopAbs_SOLID)]
    if len(solids) > 1:
        raise _step_fail(path, f"holds several solids ({len(solids)}); qr3d needs exactly one")
    if not solids:
        shells = [] if shape.IsNull() else list(_iterate(shape, TopAbs_SHELL))
        if shells and free_edges(shape):
            raise _step_fail(path, f"holds no solid, only an open shell ({free_edges(shape)} "
                             "edges bound a single face)")
        what = f"only {len(shells)} shell(s)" if shells else "no shape"
        raise _step_fail(path, f"holds no solid ({what}); qr3d needs exactly one closed solid")
    solid = solids[0]
    if not is_closed(solid):
        raise _step_fail(path, f"holds a solid with an open shell ({free_edges(solid)} edges "
                         "bound a single face)")
    if volume(solid, None) < 0:           # inside out: faces' normals point in
        solid = TopoDS.Solid(solid.Reversed())
    return BrepSolid.of(solid, str(path), unit=unit, unit_mm=unit_mm)


# ---------------------------------------------------------------- surfaces

@dataclass(frozen=True, eq=False)
class FaceSurface:
    """A face's surface as our BSplineSurface, outward (r_u x r_v points out
    of the solid), and the maps between its parameters and OCCT's.

    ``geom`` is OCCT's exact conversion; ours is it with u reversed when
    ``flipped`` (u_ours = u0 + u1 - u_geom over the domain [u0, u1]).  For
    planes and B-splines the conversion keeps the face surface's own
    parameters (``same_parameters``); for analytic and swept surfaces it
    reparameterises the circle directions (the rational form of a circle
    does not run with its angle), so face parameters go through projection.
    """

    face: TopoDS_Face
    surface: BSplineSurface
    geom: Geom_BSplineSurface
    flipped: bool
    same_parameters: bool
    kind: str                      # OCCT's surface type, e.g. "CylindricalSurface"

    def geom_uv(self, uv) -> np.ndarray:
        """Our parameters -> the conversion's (and back: the map is its own inverse)."""
        uv = np.array(uv, float).reshape(-1, 2)
        if self.flipped:
            (u0, u1), _ = self.surface.domain
            uv[:, 0] = u0 + u1 - uv[:, 0]
        return uv

    def face_uv(self, uv) -> np.ndarray:
        """Our parameters -> the face surface's own (for classifying)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        if self.same_parameters:
            return self.geom_uv(uv)
        ana = ShapeAnalysis_Surface(BRep_Tool.Surface_s(self.face))
        bounds = BRepTools.UVBounds_s(self.face)
        pts = self.surface.evaluate(uv[:, 0], uv[:, 1])
        return np.array([_into_period(ana.Surface(), *ana.ValueOfUV(gp_Pnt(*p), TOL).Coord(),
                                      bounds) for p in pts])

    def uv_of(self, point) -> tuple[float, float]:
        """Our parameters of the surface point nearest `point`."""
        (u0, u1), (v0, v1) = self.surface.domain
        proj = GeomAPI_ProjectPointOnSurf(gp_Pnt(*map(float, point)), self.geom, u0, u1, v0, v1)
        if proj.NbPoints() == 0:
            raise ValueError("the point does not project onto the face's surface")
        u, v = proj.LowerDistanceParameters()
        return tuple(self.geom_uv([(u, v)])[0])

    def to_geom(self, surf: BSplineSurface) -> Geom_BSplineSurface:
        """One of our patches (in our parameters) as an OCCT surface in the
        conversion's parameters: u reversed back if the face's was."""
        if self.flipped:
            (u0, u1), _ = self.surface.domain
            w = None if surf.weights is None else surf.weights[::-1]
            surf = BSplineSurface(surf.degree, u0 + u1 - surf.knots_u[::-1], surf.knots_v,
                                  surf.control_points[::-1], w)
        return occt_bspline(surf)


def _into_period(surface, u: float, v: float, bounds) -> tuple[float, float]:
    """Shift a periodic surface's parameters by whole periods into the face's range."""
    umin, umax, vmin, vmax = bounds

    def shift(t, lo, hi, per):
        return t if lo - 1e-9 <= t <= hi + 1e-9 else t + per * round((0.5 * (lo + hi) - t) / per)

    if surface.IsUPeriodic():
        u = shift(u, umin, umax, surface.UPeriod())
    if surface.IsVPeriodic():
        v = shift(v, vmin, vmax, surface.VPeriod())
    return u, v


def occt_bspline(surf: BSplineSurface) -> Geom_BSplineSurface:
    """Our BSplineSurface as OCCT's (same parameters)."""
    def knots(full):
        vals, mults = np.unique(full, return_counts=True)
        k, m = Array1_double(1, len(vals)), Array1_int(1, len(vals))
        for i, (t, c) in enumerate(zip(vals, mults)):
            k.SetValue(i + 1, float(t))
            m.SetValue(i + 1, int(c))
        return k, m

    nu, nv = surf.shape
    poles = Array2_gp_Pnt(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            poles.SetValue(i + 1, j + 1, gp_Pnt(*surf.control_points[i, j]))
    ku, mu = knots(surf.knots_u)
    kv, mv = knots(surf.knots_v)
    p, q = surf.degree
    if surf.weights is None:
        return Geom_BSplineSurface(poles, ku, kv, mu, mv, p, q)
    w = Array2_double(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            w.SetValue(i + 1, j + 1, float(surf.weights[i, j]))
    return Geom_BSplineSurface(poles, w, ku, kv, mu, mv, p, q)


def _our_bspline(g: Geom_BSplineSurface) -> BSplineSurface:
    """OCCT's (non-periodic) B-spline as ours: full clamped knot vectors,
    poles and weights out of 1-based arrays."""
    def seq(arr):
        return np.array([arr.Value(i) for i in range(arr.Lower(), arr.Upper() + 1)])

    nu, nv = g.NbUPoles(), g.NbVPoles()
    # element by element: the array accessors hand out OCCT's internal
    # storage (Weights() of this build even frees it twice)
    pts = np.array([[g.Pole(i, j).Coord() for j in range(1, nv + 1)] for i in range(1, nu + 1)])
    w = None
    if g.IsURational() or g.IsVRational():
        w = np.array([[g.Weight(i, j) for j in range(1, nv + 1)] for i in range(1, nu + 1)])
    return BSplineSurface((g.UDegree(), g.VDegree()), seq(g.UKnotSequence()),
                          seq(g.VKnotSequence()), pts, w)


_CONVERTIBLE = {"Plane", "CylindricalSurface", "ConicalSurface", "SphericalSurface",
                "ToroidalSurface", "SurfaceOfRevolution", "SurfaceOfLinearExtrusion",
                "BSplineSurface", "BezierSurface"}


def _whole_turn(lo: float, hi: float, period: float) -> tuple[float, float]:
    """A face's bounds in a periodic direction, as OCCT's converters take them.
    A whole turn's come out a rounding off (a cone's: -4e-13 .. 2 pi): wider than
    the period, which the torus's converter refuses, or starting just below 0,
    where the cone's makes a B-spline with no poles.  Ends within 1e-9 of the
    period's multiples are put on them, and the span is at most one period."""
    snap = lambda t: round(t / period) * period if abs(t / period - round(t / period)) < 1e-9 else t
    lo, hi = snap(lo), snap(hi)
    return lo, min(hi, lo + period)


def face_surface(face: TopoDS_Face, min_degree: int = 1) -> FaceSurface:
    """The face's surface as an exact NURBS, outward; see FaceSurface.
    min_degree raises lower degrees exactly (a plane comes as bilinear;
    the paper's codes sit on bicubics)."""
    s = BRep_Tool.Surface_s(face)                   # with the face's location applied
    basis = s.BasisSurface() if isinstance(s, Geom_RectangularTrimmedSurface) else s
    kind = type(basis).__name__.removeprefix("Geom_")
    if kind not in _CONVERTIBLE:
        raise QR3DError(None, "qr.surface", f"the face's surface is a {kind}, which qr3d "
                        "cannot take as an exact B-spline")
    umin, umax, vmin, vmax = BRepTools.UVBounds_s(face)
    if s.IsUPeriodic():
        umin, umax = _whole_turn(umin, umax, s.UPeriod())
    if s.IsVPeriodic():
        vmin, vmax = _whole_turn(vmin, vmax, s.VPeriod())
    if kind in ("BSplineSurface", "BezierSurface"):
        g = GeomConvert.SurfaceToBSplineSurface_s(s)          # a copy: ours to change
        if g is s:
            g = Geom_BSplineSurface(s)
    else:   # unbounded or periodic: bound it to the face first.  Floats and both
            # senses given: with ints, pybind picks the overload that trims one direction
        g = GeomConvert.SurfaceToBSplineSurface_s(Geom_RectangularTrimmedSurface(
            s, float(umin), float(umax), float(vmin), float(vmax), True, True))
    if g.IsUPeriodic():
        g.SetUNotPeriodic()
    if g.IsVPeriodic():
        g.SetVNotPeriodic()
    ours = _our_bspline(g)
    # does the conversion keep the face surface's parameters?  Sampled off the
    # quarter points: a rational circle runs with its angle at its knots and arc
    # midpoints, and a half circle's fall on a uniform grid of 5
    (a0, a1), (b0, b1) = ours.domain
    at = np.array([0.0, 0.137, 0.318, 0.5, 0.641, 0.873, 1.0])
    ua, ub, va, vb = max(a0, umin), min(a1, umax), max(b0, vmin), min(b1, vmax)
    us, vs = ua + at * (ub - ua), va + at * (vb - va)
    dev = max(s.Value(u, v).Distance(g.Value(u, v)) for u in us for v in vs)
    same = dev <= 1e-9 * max(ours.scale, 1.0)
    flipped = face.Orientation() == TopAbs_REVERSED
    if flipped:
        ours = BSplineSurface(ours.degree, a0 + a1 - ours.knots_u[::-1], ours.knots_v,
                              ours.control_points[::-1],
                              None if ours.weights is None else ours.weights[::-1])
    if min(ours.degree) < min_degree:
        # our own elevation: OCCT 8's IncreaseDegree fails on the rational
        # (circle) direction of a converted cylinder, cone or torus
        ours = ours.elevated(min_degree, min_degree)
    return FaceSurface(face, ours, g, flipped, same, kind)


def face_bspline(face: TopoDS_Face, min_degree: int = 1) -> BSplineSurface:
    """The face's surface as our exact BSplineSurface, normal outward."""
    return face_surface(face, min_degree).surface


# ---------------------------------------------------------------- where

def _vertex(point):
    return BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, point))).Vertex()


def face_nearest(solid: BrepSolid | TopoDS_Solid, point,
                 max_mm: float = 1.0) -> tuple[int, float, tuple[float, float]]:
    """(index, distance in mm, (u, v)) of the face nearest `point`; (u, v)
    are our BSplineSurface's parameters of the foot point, which lies in
    the trimmed face.  A tie (a point over an edge) goes to a face whose
    interior holds the foot point, then to the lower index.  A QR3DError
    at ``qr.at.point`` if the nearest face is farther than max_mm."""
    solid = BrepSolid.of(solid)
    p = np.asarray(point, float)
    vertex = _vertex(p)
    boxes = []
    for i, f in enumerate(solid.faces):   # cheap lower bounds first: box distances
        box = Bnd_Box()
        BRepBndLib.Add_s(f, box)
        lo, hi = np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())
        boxes.append((float(np.linalg.norm(np.maximum(0, np.maximum(lo - p, p - hi)))), i))
    best = None                           # (distance, not interior, index, foot)
    for lower, i in sorted(boxes):
        if best is not None and lower > best[0] + 1e-7:
            break
        dss = BRepExtrema_DistShapeShape(vertex, solid.faces[i])
        if not dss.IsDone() or dss.NbSolution() == 0:
            continue
        d = dss.Value()
        inner = dss.SupportTypeShape2(1) == BRepExtrema_SupportType.BRepExtrema_IsInFace
        cand = (d, not inner, i, dss.PointOnShape2(1).Coord())
        if best is None or d < best[0] - 1e-7 or (abs(d - best[0]) <= 1e-7 and cand[1:3] < best[1:3]):
            best = cand
    if best is None:
        raise QR3DError(solid.file, "qr.at.point", "the solid has no face to put the code on")
    d, _, i, foot = best
    if d > max_mm:
        raise QR3DError(solid.file, "qr.at.point", f"the point is {d:.3g} mm from the nearest "
                        f"face (face:{i}); it must lie within {max_mm:g} mm of the face")
    u, v = face_surface(solid.faces[i]).uv_of(foot)
    return i, float(d), (float(u), float(v))


def seam_distance(face: TopoDS_Face, point) -> float | None:
    """How far (mm) `point` is from the face's seam, the edge where a face that
    closes on itself (a whole cylinder, cone, sphere) meets itself; None if it
    has none."""
    return _edges_distance(face, point, lambda e: BRep_Tool.IsClosed_s(e, face))


def pole_distance(face: TopoDS_Face, point) -> float | None:
    """How far (mm) `point` is from the face's nearest pole, a point its parameter
    lines meet at (the top of a sphere: OCCT's degenerated edge there); None if
    it has none."""
    return _edges_distance(face, point, BRep_Tool.Degenerated_s)


def _edges_distance(face: TopoDS_Face, point, which) -> float | None:
    """The least distance (mm) from `point` to the face's edges `which` picks."""
    edges = [e for e in (TopoDS.Edge(x) for x in _iterate(face, TopAbs_EDGE)) if which(e)]
    if not edges:
        return None
    v = _vertex(np.asarray(point, float))
    return min(BRepExtrema_DistShapeShape(v, e).Value() for e in edges)


def code_clearance(face: TopoDS_Face | FaceSurface, uv, outline: bool = True) -> float:
    """How far the points at our parameters `uv` (N, 2) -- a code's outline
    with its buffer and transient zones, sampled -- stay inside the face's
    trim boundary (outer wire and holes), in mm: the least 3D distance to
    the face's edges (a lower bound on the distance along the surface).

    Negative when they do not fit: minus the distance for a point outside
    the trimmed face, in a hole or beyond the surface's domain; and, when
    the points are an `outline` in order, minus the depth of any piece of
    the boundary inside it (a hole within the code square)."""
    fs = face if isinstance(face, FaceSurface) else face_surface(face)
    uv = np.asarray(uv, float).reshape(-1, 2)
    (u0, u1), (v0, v1) = fs.surface.domain
    clip = np.column_stack([np.clip(uv[:, 0], u0, u1), np.clip(uv[:, 1], v0, v1)])
    d1 = fs.surface.derivatives(clip[:, 0], clip[:, 1], order=1)
    pts = d1[:, 0, 0]
    # beyond the domain: how far, to first order (the surface's speed x the step)
    beyond = (np.linalg.norm(d1[:, 1, 0], axis=1) * np.abs(uv[:, 0] - clip[:, 0])
              + np.linalg.norm(d1[:, 0, 1], axis=1) * np.abs(uv[:, 1] - clip[:, 1]))
    in_domain = beyond <= 1e-12 * fs.surface.scale
    classifier = IntTools_FClass2d(fs.face, TOL)
    edges = [TopoDS.Edge(e) for e in _iterate(fs.face, TopAbs_EDGE)
             if not BRep_Tool.Degenerated_s(TopoDS.Edge(e))]
    compound = TopoDS_Compound()
    builder = BRep_Builder()
    builder.MakeCompound(compound)
    for e in edges:
        builder.Add(compound, e)
    dss = BRepExtrema_DistShapeShape()
    dss.LoadS2(compound)
    worst = np.inf
    for p, (fu, fv), ok, out in zip(pts, fs.face_uv(clip), in_domain, beyond):
        dss.LoadS1(_vertex(p))
        dss.Perform()
        d = dss.Value()
        inside = ok and classifier.Perform(gp_Pnt2d(fu, fv)) == TopAbs_IN
        worst = min(worst, d if inside else -(d + out))
    depth = _depth_inside(fs, edges, uv, pts) if outline and len(uv) >= 3 else 0.0
    return float(min(worst, -depth) if depth > 0 else worst)


def _depth_inside(fs: FaceSurface, edges, uv: np.ndarray, pts: np.ndarray) -> float:
    """How deep the face's boundary reaches into the outline (0: not at
    all), from points along every edge (a hole lies wholly inside or out)."""
    from shapely.geometry import Point, Polygon

    region = Polygon(uv)
    deepest = 0.0
    for e in edges:
        curve = BRepAdaptor_Curve(e)
        for t in np.linspace(curve.FirstParameter(), curve.LastParameter(), 9):
            q = np.array(curve.Value(t).Coord())
            if region.contains(Point(fs.uv_of(q))):
                deepest = max(deepest, float(np.linalg.norm(pts - q, axis=1).min()))
    return deepest


def rectangle_outline(u: tuple[float, float], v: tuple[float, float], n: int = 16) -> np.ndarray:
    """(4n, 2) parameters around the rectangle u x v, n per side, corners included."""
    t = np.linspace(0.0, 1.0, n, endpoint=False)
    (a, b), (c, d) = u, v
    return np.concatenate([np.column_stack([a + (b - a) * t, np.full(n, c)]),
                           np.column_stack([np.full(n, b), c + (d - c) * t]),
                           np.column_stack([b - (b - a) * t, np.full(n, d)]),
                           np.column_stack([np.full(n, a), d - (d - c) * t])])


# ---------------------------------------------------------------- replacing

def check_code_fits(face: TopoDS_Face | FaceSurface, index: int, u: tuple[float, float],
                    v: tuple[float, float], *, file: str | None = None) -> float:
    """The clearance (mm) of the code's patch u x v (our parameters: the code
    with its buffer and transient zones) inside face:index, sampled every
    0.25 mm or so along its outline; a QR3DError at ``qr.at`` saying by how
    much it does not fit."""
    fs = face if isinstance(face, FaceSurface) else face_surface(face)
    (ua, uf), (vg, vl) = u, v
    corners = fs.surface.evaluate(np.clip([ua, uf, uf, ua], *fs.surface.domain[0]),
                                  np.clip([vg, vg, vl, vl], *fs.surface.domain[1]))
    side = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).max()
    n = int(np.clip(np.ceil(side / 0.25), 16, 512))
    clear = code_clearance(fs, rectangle_outline((ua, uf), (vg, vl), n))
    if clear <= 0:
        raise QR3DError(file, "qr.at", f"the code with its buffer and transient zones does not "
                        f"fit in face:{index}: it crosses the face's boundary by {-clear:.3g} mm")
    return clear



def _check_patches(fs: FaceSurface, patches: Sequence[BSplineSurface], middle: int) -> None:
    """The embedding's patches: the others are the face's surface (split by
    knot insertion), the middle one meets it along its whole boundary."""
    tol = max(TOL, 1e-9 * fs.surface.scale)
    for k, patch in enumerate(patches):
        (a, b), (c, d) = patch.domain
        if k == middle:
            t = np.linspace(0.0, 1.0, 33)
            u = np.concatenate([a + (b - a) * t, np.full(33, b), a + (b - a) * t, np.full(33, a)])
            v = np.concatenate([np.full(33, c), c + (d - c) * t, np.full(33, d), c + (d - c) * t])
            what = "the grooved patch's boundary"
        else:
            g = np.linspace(0.0, 1.0, 5)
            u, v = (x.ravel() for x in np.meshgrid(a + (b - a) * g, c + (d - c) * g))
            what = f"patch {k}"
        dev = np.linalg.norm(patch.evaluate(u, v) - fs.surface.evaluate(u, v), axis=1).max()
        if dev > tol:
            raise ValueError(f"{what} is {dev:.3g} mm off the face's surface; only the "
                             "grooved patch's interior may move")


def _iso_edge(g: Geom_BSplineSurface, along_u: bool, at: float, t0: float, t1: float, va, vb):
    """The edge along an iso-line of g (v = at when along_u, else u = at)
    from t0 to t1, with its exact pcurve on g."""
    curve = g.VIso(at) if along_u else g.UIso(at)
    edge = BRepBuilderAPI_MakeEdge(curve, va, vb, t0, t1).Edge()
    line = (Geom2d_Line(gp_Pnt2d(0.0, at), gp_Dir2d(1.0, 0.0)) if along_u
            else Geom2d_Line(gp_Pnt2d(at, 0.0), gp_Dir2d(0.0, 1.0)))
    BRep_Builder().UpdateEdge(edge, line, g, TopLoc_Location(), TOL)
    return edge


def replace_face_surface(solid: BrepSolid | TopoDS_Solid, index: int,
                         surfaces: Sequence[BSplineSurface],
                         cuts=None, *, middle: int = 2) -> TopoDS_Solid:
    """The solid with face `index` carrying an embedding's patches.

    surfaces are the embedding's five patches (left, bottom, middle =
    grooved, top, right) in our parameters of the face's surface; cuts,
    if given, ((u_A, u_F), (v_G, v_L)), must be the middle patch's domain.
    The face is split along the middle patch's four iso-lines: the middle
    piece becomes a new face on the grooved patch, the rest stays the
    original face on its original surface with the rectangle as a new hole
    (the four outer patches are that surface split by knot insertion, so
    this keeps them bit-identical).  Every other face, edge and vertex is
    the solid's own.  A QR3DError if the rectangle is not inside the face.
    """
    solid = BrepSolid.of(solid)
    face = solid.faces[index]
    fs = face_surface(face)
    patches = list(surfaces)
    mid = patches[middle]
    (ua, uf), (vg, vl) = mid.domain
    if cuts is not None and not np.allclose(np.asarray(cuts, float), [[ua, uf], [vg, vl]],
                                            rtol=0, atol=1e-12 * fs.surface.scale):
        raise ValueError(f"cuts {cuts} are not the middle patch's domain {mid.domain}")
    _check_patches(fs, patches, middle)
    check_code_fits(fs, index, (ua, uf), (vg, vl), file=solid.file)
    B = BRep_Builder()
    g = fs.to_geom(mid)
    gu0, gu1, gv0, gv1 = g.Bounds()
    verts = [BRepBuilderAPI_MakeVertex(g.Value(u, v)).Vertex()
             for u, v in ((gu0, gv0), (gu1, gv0), (gu1, gv1), (gu0, gv1))]
    # counter-clockwise in g's parameters: bottom, right, top, left
    edges = [_iso_edge(g, True, gv0, gu0, gu1, verts[0], verts[1]),
             _iso_edge(g, False, gu1, gv0, gv1, verts[1], verts[2]),
             _iso_edge(g, True, gv1, gu0, gu1, verts[3], verts[2]),
             _iso_edge(g, False, gu0, gv0, gv1, verts[0], verts[3])]
    loop = TopoDS_Wire()
    B.MakeWire(loop)
    for e, o in zip(edges, (TopAbs_FORWARD, TopAbs_FORWARD, TopAbs_REVERSED, TopAbs_REVERSED)):
        B.Add(loop, e.Oriented(o))
    loop.Closed(True)
    inner = TopoDS_Face()
    B.MakeFace(inner, g, TopLoc_Location(), TOL)
    B.Add(inner, loop)

    # the rest of the face: its own surface and wires, and the loop as a hole
    fwd = TopoDS.Face(face.Oriented(TopAbs_FORWARD))
    outer = TopoDS.Face(fwd.EmptyCopied())
    for w in _children(fwd):
        B.Add(outer, w)
    B.NaturalRestriction(outer, False)
    for e, along_u, at in zip(edges, (True, False, True, False), (gv0, gu1, gv1, gu0)):
        if fs.same_parameters:            # g's parameters are the face's: the same lines
            line = (Geom2d_Line(gp_Pnt2d(0.0, at), gp_Dir2d(1.0, 0.0)) if along_u
                    else Geom2d_Line(gp_Pnt2d(at, 0.0), gp_Dir2d(0.0, 1.0)))
            B.UpdateEdge(e, line, outer, TOL)
        else:   # the circle directions are reparameterised: project (ShapeFix, here only)
            ShapeFix_Edge().FixAddPCurve(e, outer, False, TOL)
            BRepLib.SameParameter_s(e, TOL)
    B.Add(outer, loop.Reversed())
    centre = fs.face_uv([((ua + uf) / 2, (vg + vl) / 2)])[0]
    if IntTools_FClass2d(outer, TOL).Perform(gp_Pnt2d(*centre)) != TopAbs_OUT:
        raise RuntimeError("the hole for the grooved patch came out inside out")
    new = [outer.Oriented(face.Orientation()), inner.Oriented(face.Orientation())]
    result = _with_face_replaced(solid.solid, face, new)
    if not is_closed(result) or not is_valid(result):
        raise RuntimeError(f"replacing face:{index} did not give a valid closed solid")
    return result


def with_grooved_face(solid: BrepSolid | TopoDS_Solid, index: int,
                      surfaces: Sequence[BSplineSurface], *, middle: int = 2) -> tuple[BrepSolid, int]:
    """replace_face_surface, and where the grooved face went: the rest of
    the face keeps its index, the grooved face follows it (the shell is
    rebuilt with the two in the old face's place)."""
    part = BrepSolid.of(solid)
    new = BrepSolid.of(replace_face_surface(part, index, surfaces, middle=middle), part.file,
                       unit=part.unit, unit_mm=part.unit_mm)
    k = index + 1
    g = BRep_Tool.Surface_s(new.faces[k])
    if not isinstance(g, Geom_BSplineSurface) or \
            (g.NbUPoles(), g.NbVPoles()) != tuple(surfaces[middle].control_points.shape[:2]):
        raise RuntimeError(f"the grooved face is not face:{k} of the new solid")
    return new, k


def _with_face_replaced(solid: TopoDS_Solid, old: TopoDS_Face, new: list) -> TopoDS_Solid:
    """A copy of the solid's shells with `old` (as the explorer gives it) replaced
    by the faces `new` (in the same, global, context); everything else shared."""
    B = BRep_Builder()
    out = TopoDS.Solid(solid.EmptyCopied())
    for shell in _children(solid):
        faces = list(_children(shell))
        if not any(f.IsSame(old) for f in faces):
            B.Add(out, shell)
            continue
        ns = TopoDS.Shell(shell.EmptyCopied())
        for f in faces:
            for g in (new if f.IsSame(old) else [f]):
                B.Add(ns, g)
        ns.Closed(BRep_Tool.IsClosed_s(ns))
        B.Add(out, ns)
    return out


# ---------------------------------------------------------------- writing

def step_bytes(solid, name: str = "part", schema: str = "AP214IS",
               record: dict | None = None) -> bytes:
    """The solid as a STEP file (mm, the given schema) in memory, so a
    command can write it together with its other outputs, all or none.
    record (JSON-able: an embedded code's `qr`) goes into the header's
    FILE_DESCRIPTION, where other CAD tools ignore it (header_record)."""
    solid = solid.solid if isinstance(solid, BrepSolid) else solid
    STEPControl_Controller.Init_s()
    saved = {k: Interface_Static.CVal_s(k) for k in ("write.step.unit", "write.step.schema")}
    try:
        Interface_Static.SetCVal_s("write.step.unit", "MM")
        Interface_Static.SetCVal_s("write.step.schema", schema)
        Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
        with quiet_occt(), tempfile.TemporaryDirectory(prefix="qr3d-step-") as tmp:
            writer = STEPControl_Writer()
            if writer.Transfer(solid, STEPControl_AsIs) != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise RuntimeError("Open CASCADE could not transfer the solid to STEP")
            APIHeaderSection_MakeHeader(writer.Model()).SetName(TCollection_HAsciiString(name))
            out = Path(tmp) / "part.step"
            if writer.Write(str(out)) != IFSelect_ReturnStatus.IFSelect_RetDone:
                raise RuntimeError("Open CASCADE could not write the STEP file")
            data = out.read_bytes()
            return data if record is None else _with_description(data, record)
    finally:
        for k, v in saved.items():
            if v:
                Interface_Static.SetCVal_s(k, v)


def write_step(solid, path: str | os.PathLike, schema: str = "AP214IS",
               record: dict | None = None) -> None:
    """Write the solid as STEP (mm) to path atomically (qr3d_slice.atomic)."""
    atomic_write(path, step_bytes(solid, Path(path).name, schema, record))


# The header's FILE_DESCRIPTION carries what qr3d knows about the code
# (ISO 10303-21 allows any list of strings there): a tag, then the record as
# ASCII JSON in chunks (short strings for readers with line limits).
RECORD_TAG = "qr3d-embedded/1"
_DESCRIPTION = re.compile(rb"FILE_DESCRIPTION\s*\(\s*\((.*?)\)\s*,\s*'([^']*)'\s*\)\s*;", re.DOTALL)
_P21_STRING = re.compile(r"'((?:[^']|'')*)'")


def _p21(text: str) -> str:
    return "'" + text.replace("\\", "\\\\").replace("'", "''") + "'"


def _with_description(data: bytes, record: dict) -> bytes:
    text = json.dumps(record, ensure_ascii=True, separators=(",", ":"), allow_nan=False)
    chunks = [RECORD_TAG] + [text[i:i + 200] for i in range(0, len(text), 200)]
    m = _DESCRIPTION.search(data)
    if m is None:
        raise RuntimeError("Open CASCADE wrote a STEP file without FILE_DESCRIPTION")
    new = ("FILE_DESCRIPTION((" + ",\n  ".join(_p21(c) for c in chunks) + "),'2;1');").encode()
    return data[:m.start()] + new + data[m.end():]


def header_record(path: str | os.PathLike) -> dict | None:
    """The record step_bytes put in a STEP file's header, or None."""
    with open(path, "rb") as f:
        head = f.read(1 << 20)
    end = head.find(b"ENDSEC")
    m = _DESCRIPTION.search(head, 0, end if end >= 0 else len(head))
    if m is None:
        return None
    strings = [x.replace("''", "'").replace("\\\\", "\\")
               for x in _P21_STRING.findall(m.group(1).decode("ascii", "replace"))]
    if not strings or strings[0] != RECORD_TAG:
        return None
    try:
        rec = json.loads("".join(strings[1:]))
    except ValueError:
        raise _step_fail(path, f"has a damaged {RECORD_TAG} record in its header") from None
    if not isinstance(rec, dict):
        raise _step_fail(path, f"has a damaged {RECORD_TAG} record in its header")
    return rec


# ---------------------------------------------------------------- slicing

def _edge_points(edge, deflection: float) -> np.ndarray:
    """Points along the edge, in the edge's direction, chords within
    `deflection` of the exact curve."""
    curve = BRepAdaptor_Curve(edge)
    a, b = curve.FirstParameter(), curve.LastParameter()
    disc = GCPnts_QuasiUniformDeflection(curve, deflection, a, b, GeomAbs_C0)
    if disc.IsDone() and disc.NbPoints() >= 2:
        pts = np.array([disc.Value(i).Coord() for i in range(1, disc.NbPoints() + 1)])
    else:   # the quasi-uniform rule gives up on some fitted curves; this one does not
        tan = GCPnts_TangentialDeflection(curve, a, b, 0.1, deflection, 2)
        pts = np.array([tan.Value(i).Coord() for i in range(1, tan.NbPoints() + 1)])
    return pts[::-1] if edge.Orientation() == TopAbs_REVERSED else pts


JOIN_MM = 1e-5      # section pieces whose ends are this close are one curve


def section_rings(solid, z: float, deflection: float = 1e-3, *, exclude: Sequence[int] = (),
                  curves: Sequence[np.ndarray] = ()) -> list[np.ndarray]:
    """The closed curves where the plane at height z cuts the solid, as
    (N, 2) point rings (first point not repeated); chords are within
    `deflection` mm of the exact section curves.

    Faces listed in `exclude` (explorer order) are not cut by Open CASCADE;
    `curves` are their section pieces from elsewhere ((N, 2) or (N, 3)
    polylines, open or closed), joined to the rest end to end.  This is for
    an embedded code's grooved patch: OCCT's surface/plane intersector is
    slow (seconds a plane) and misses pieces on it (docs/step.md)."""
    part = BrepSolid.of(solid)
    shape = part.solid
    if exclude:
        shape = TopoDS_Compound()
        BRep_Builder().MakeCompound(shape)
        for i, f in enumerate(part.faces):
            if i not in set(exclude):
                BRep_Builder().Add(shape, f)
    sec = BRepAlgoAPI_Section(shape, gp_Pln(gp_Pnt(0.0, 0.0, float(z)), gp_Dir(0.0, 0.0, 1.0)),
                              False)
    sec.Approximation(True)        # intersection curves fitted to OCCT's tolerance, not polylines
    sec.Build()
    if not sec.IsDone():
        raise RuntimeError(f"Open CASCADE could not cut the solid at z = {z:g}")
    pieces = [_edge_points(TopoDS.Edge(e), deflection)[:, :2] for e in _iterate(sec.Shape(), TopAbs_EDGE)
              if not BRep_Tool.Degenerated_s(TopoDS.Edge(e))]
    pieces += [np.asarray(c, float)[:, :2] for c in curves if len(c) >= 2]
    return _chain(pieces, z)


def _chain(pieces: list[np.ndarray], z: float) -> list[np.ndarray]:
    """Join polylines end to end into closed rings; an open end is an error
    (a missed piece of the section), not a silently wrong layer."""
    from scipy.spatial import cKDTree

    rings, open_ = [], []
    for p in pieces:
        (rings if len(p) >= 4 and np.linalg.norm(p[0] - p[-1]) <= JOIN_MM else open_).append(p)
    rings = [r[:-1] for r in rings]
    if open_:
        ends = np.array([e for p in open_ for e in (p[0], p[-1])])   # 2k: head, 2k+1: tail
        tree = cKDTree(ends)
        used = np.zeros(len(open_), bool)
        for start in range(len(open_)):
            if used[start]:
                continue
            used[start] = True
            chain, tail = [open_[start]], open_[start][-1]
            while np.linalg.norm(tail - chain[0][0]) > JOIN_MM:
                near = [j for j in tree.query_ball_point(tail, JOIN_MM) if not used[j // 2]]
                if not near:
                    raise RuntimeError(f"the section at z = {z:g} does not close near "
                                       f"({tail[0]:.4f}, {tail[1]:.4f}): a piece is missing")
                j = near[0]
                used[j // 2] = True
                nxt = open_[j // 2] if j % 2 == 0 else open_[j // 2][::-1]
                chain.append(nxt[1:])
                tail = nxt[-1]
            ring = np.concatenate(chain)
            rings.append(ring[:-1] if np.linalg.norm(ring[0] - ring[-1]) <= JOIN_MM else ring)
    return [r for r in rings if len(r) >= 3]


def section_polygons(solid, z: float, deflection: float = 1e-3, *, exclude: Sequence[int] = (),
                     curves: Sequence[np.ndarray] = ()):
    """The section of the exact B-rep at height z as a shapely MultiPolygon:
    rings nested by containment (a ring inside an odd number of others is a
    hole of the smallest one around it).  exclude, curves: see section_rings."""
    import shapely
    from shapely.geometry import MultiPolygon, Polygon

    rings = [Polygon(r) for r in section_rings(solid, z, deflection, exclude=exclude,
                                               curves=curves)]
    rings = sorted((r for r in rings if r.area > 0), key=lambda r: -r.area)
    depth, parent = [0] * len(rings), [None] * len(rings)
    for i, r in enumerate(rings):
        probe = r.exterior.interpolate(0.0)
        for j in range(i):                         # larger rings only
            if rings[j].contains(probe) or rings[j].covers(r):
                depth[i] += 1
                if parent[i] is None or rings[j].area < rings[parent[i]].area:
                    parent[i] = j
    shells = {i: [] for i in range(len(rings)) if depth[i] % 2 == 0}
    for i in range(len(rings)):
        if depth[i] % 2 == 1:
            shells[parent[i]].append(rings[i].exterior.coords)
    polys = [shapely.make_valid(Polygon(rings[i].exterior.coords, holes))
             for i, holes in shells.items()]
    out = []
    for p in polys:
        out.extend(p.geoms if hasattr(p, "geoms") else [p])
    return MultiPolygon([p for p in out if isinstance(p, Polygon) and not p.is_empty])
