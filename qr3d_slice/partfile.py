"""The part file (``qr3d-part/1``): read it into the typed model, write it back.

This is the JSON edge: the model (`model.py`) knows no JSON, and no stage
after the reader parses a document again.  The shared part-format.md is
the contract.  Every rule there is checked here, and every error names the
offending field by its JSON path (``surfaces.top.knots_u[7]``; ``$`` for
the document).  Geometric rules that need the B-spline core (height field,
closed shell, qr.at.point distance) live in part_checks.py; read_part runs
them unless told not to.

Decisions where the format page is silent are listed in
docs/part-format-notes.md.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import qrcode
from .bspline import BSplineSurface
from .errors import QR3DError, json_path
from .jsonio import dumps_pretty, load_json_file, type_name
from .model import (
    Closed,
    CompositeSurface,
    EmbeddedCode,
    Part,
    QRAt,
    QRSpec,
    Slab,
    StepSolid,
    Surface,
)
from .part_checks import check_part
from .profile import load_profile, overrides_with_sets

FORMAT = "qr3d-part/1"
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
MAX_PER_DIRECTION = 1000
MAX_PER_SURFACE = 250_000
MAX_COORD = 1e5
MAX_KNOT = 1e6
WEIGHT_RANGE = (1e-6, 1e6)
MAX_DEGREE = 5

QR_DEFAULTS = {"ecc": "M", "version": None, "module_mm": None, "alpha": 3.0,
               "rotate_deg": 0.0, "ob_lim": 0.15, "max_offsets": 8, "local_offsets": 0}


# ---------------------------------------------------------------- checking helpers

class _Reader:
    """Type checks that raise QR3DError naming file and JSON path."""

    def __init__(self, file: str):
        self.file = file

    def fail(self, path: tuple, message: str) -> QR3DError:
        return QR3DError(self.file, json_path(*path), message)

    def obj(self, v: Any, path: tuple, required: Iterable[str], optional: Iterable[str]) -> dict:
        if not isinstance(v, dict):
            raise self.fail(path, f"must be an object, not {type_name(v)}")
        required, optional = list(required), list(optional)
        for k in v:
            if k not in required and k not in optional:
                raise self.fail(path + (k,), "unknown key" + _known(required + optional))
        for k in required:
            if k not in v:
                raise self.fail(path + (k,), "required field is missing")
        return v

    def string(self, v: Any, path: tuple) -> str:
        if not isinstance(v, str):
            raise self.fail(path, f"must be a string, not {type_name(v)}")
        return v

    def number(self, v: Any, path: tuple, lo: float | None = None, hi: float | None = None,
               *, lo_open: bool = False, hi_open: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(path, f"must be a number, not {type_name(v)}")
        x = float(v)
        if (lo is not None and (x < lo or (lo_open and x == lo))) or \
           (hi is not None and (x > hi or (hi_open and x == hi))):
            raise self.fail(path, f"must be in {_interval(lo, hi, lo_open, hi_open)}, not {v!r}")
        return x

    def integer(self, v: Any, path: tuple, lo: int, hi: int) -> int:
        # integers only: not booleans, not 3.0
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(path, f"must be an integer, not {type_name(v)}"
                            + (f" {v!r}" if isinstance(v, float) else ""))
        if not lo <= v <= hi:
            raise self.fail(path, f"must be in {lo}..{hi}, not {v}")
        return v

    def name(self, v: Any, path: tuple, what: str) -> str:
        s = self.string(v, path)
        if not NAME_RE.fullmatch(s) or ".." in s:
            raise self.fail(path, f"{what} {s!r} must match [A-Za-z0-9][A-Za-z0-9._-]{{0,63}}"
                            " and not contain '..'")
        return s


def _known(keys: list[str]) -> str:
    return f" (known: {', '.join(keys)})" if keys else ""


def _interval(lo, hi, lo_open, hi_open) -> str:
    if hi is None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


# ---------------------------------------------------------------- arrays

_NUM = (int, float)


def _check_flat_numbers(r: _Reader, items: list, path: tuple) -> None:
    """All of items are JSON numbers (not booleans); name the first that is not."""
    if set(map(type, items)) <= {int, float}:
        return
    for k, x in enumerate(items):
        if type(x) not in _NUM:
            raise r.fail(path + (k,), f"must be a number, not {type_name(x)}")


def _read_net(r: _Reader, v: Any, path: tuple, depth3: bool) -> np.ndarray:
    """control_points (nu, nv, 3) when depth3, else weights (nu, nv)."""
    if not isinstance(v, list):
        raise r.fail(path, f"must be an array of rows, not {type_name(v)}")
    if not v:
        raise r.fail(path, "must not be empty")
    if len(v) > MAX_PER_DIRECTION:
        raise r.fail(path, f"{len(v)} rows in u; at most {MAX_PER_DIRECTION} per direction")
    for i, row in enumerate(v):
        if not isinstance(row, list):
            raise r.fail(path + (i,), f"must be an array (a row of the net), not {type_name(row)}")
    nv = len(v[0])
    for i, row in enumerate(v):
        if len(row) != nv:
            raise r.fail(path + (i,), f"row has {len(row)} entries, row 0 has {nv}: the net"
                         " must be rectangular")
    if nv == 0:
        raise r.fail(path + (0,), "row must not be empty")
    if nv > MAX_PER_DIRECTION:
        raise r.fail(path + (0,), f"{nv} points in v; at most {MAX_PER_DIRECTION} per direction")
    if len(v) * nv > MAX_PER_SURFACE:
        raise r.fail(path, f"{len(v)} x {nv} = {len(v) * nv} control points; at most"
                     f" {MAX_PER_SURFACE} per surface")
    if depth3:
        for i, row in enumerate(v):
            if not all(type(pt) is list and len(pt) == 3 for pt in row):
                j = next(j for j, pt in enumerate(row) if not (type(pt) is list and len(pt) == 3))
                pt = row[j]
                what = f"{len(pt)} numbers" if isinstance(pt, list) else type_name(pt)
                raise r.fail(path + (i, j), f"must be a point [x, y, z], not {what}")
            flat = list(itertools.chain.from_iterable(row))
            if not set(map(type, flat)) <= {int, float}:
                for j, pt in enumerate(row):
                    _check_flat_numbers(r, pt, path + (i, j))
    else:
        for i, row in enumerate(v):
            _check_flat_numbers(r, row, path + (i,))
    return np.array(v, dtype=np.float64)


def _first_index(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(k) for k in np.argwhere(mask)[0])


def _read_knots(r: _Reader, v: Any, path: tuple, degree: int, n: int, direction: str) -> np.ndarray:
    if not isinstance(v, list):
        raise r.fail(path, f"must be an array of numbers, not {type_name(v)}")
    want = n + degree + 1
    if len(v) != want:
        raise r.fail(path, f"has {len(v)} knots; {n} control points in {direction} with degree"
                     f" {degree} need {n} + {degree} + 1 = {want}")
    _check_flat_numbers(r, v, path)
    k = np.array(v, dtype=np.float64)
    big = np.abs(k) > MAX_KNOT
    if big.any():
        i = _first_index(big)[0]
        raise r.fail(path + (i,), f"|knot| must be <= {MAX_KNOT:g}, not {v[i]!r}")
    dec = np.diff(k) < 0
    if dec.any():
        i = _first_index(dec)[0] + 1
        raise r.fail(path + (i,), f"knots must be non-decreasing: {v[i]!r} after {v[i - 1]!r}")
    if k[0] == k[-1]:
        raise r.fail(path, "the knot range is empty (first knot equals last)")
    # clamped: each end value repeated exactly degree + 1 times
    first = int(np.count_nonzero(k == k[0]))
    last = int(np.count_nonzero(k == k[-1]))
    for mult, end, at in ((first, "first", first - 1), (last, "last", len(k) - last)):
        if mult != degree + 1:
            raise r.fail(path + (at,) if mult > degree + 1 else path,
                         f"not clamped: the {end} knot is repeated {mult} times; degree {degree}"
                         f" needs exactly {degree + 1}")
    interior = k[first:len(k) - last]
    if interior.size:
        values, starts, counts = np.unique(interior, return_index=True, return_counts=True)
        over = counts > degree
        if over.any():
            j = int(np.argmax(over))
            i = first + int(starts[j])
            raise r.fail(path + (i,), f"interior knot {values[j]:g} repeated {counts[j]} times;"
                         f" at most the degree ({degree})")
    return k


def _read_patch(r: _Reader, v: Any, path: tuple) -> BSplineSurface:
    r.obj(v, path, ("degree", "knots_u", "knots_v", "control_points"), ("weights",))
    deg = v["degree"]
    if not isinstance(deg, list) or len(deg) != 2:
        raise r.fail(path + ("degree",), "must be [p, q], two integers"
                     + ("" if not isinstance(deg, list) else f", not {len(deg)} values"))
    p = r.integer(deg[0], path + ("degree", 0), 1, MAX_DEGREE)
    q = r.integer(deg[1], path + ("degree", 1), 1, MAX_DEGREE)
    cp = _read_net(r, v["control_points"], path + ("control_points",), depth3=True)
    nu, nv = cp.shape[:2]
    if nu < p + 1:
        raise r.fail(path + ("control_points",), f"{nu} rows in u; degree {p} needs at least {p + 1}")
    if nv < q + 1:
        raise r.fail(path + ("control_points", 0), f"{nv} points in v; degree {q} needs at least {q + 1}")
    big = np.abs(cp) > MAX_COORD
    if big.any():
        i, j, c = _first_index(big)
        raise r.fail(path + ("control_points", i, j, c),
                     f"|coordinate| must be <= {MAX_COORD:g} mm, not {cp[i, j, c]:g}")
    ku = _read_knots(r, v["knots_u"], path + ("knots_u",), p, nu, "u")
    kv = _read_knots(r, v["knots_v"], path + ("knots_v",), q, nv, "v")
    w = v.get("weights")
    weights = None
    if w is not None:
        weights = _read_net(r, w, path + ("weights",), depth3=False)
        if weights.shape != (nu, nv):
            raise r.fail(path + ("weights",), f"is {weights.shape[0]} x {weights.shape[1]};"
                         f" the control net is {nu} x {nv}")
        lo, hi = WEIGHT_RANGE
        bad = (weights < lo) | (weights > hi)
        if bad.any():
            i, j = _first_index(bad)
            raise r.fail(path + ("weights", i, j), f"must be in [{lo:g}, {hi:g}], not {weights[i, j]:g}")
    return BSplineSurface(degree=(p, q), knots_u=ku, knots_v=kv, control_points=cp, weights=weights)


def _read_surface(r: _Reader, v: Any, path: tuple) -> Surface:
    if isinstance(v, dict) and "patches" in v:
        extra = [k for k in v if k != "patches"]
        if extra:
            raise r.fail(path + (extra[0],), "a composite surface has only \"patches\";"
                         " its B-spline fields go in each patch")
        patches = v["patches"]
        if not isinstance(patches, list) or not patches:
            raise r.fail(path + ("patches",), "must be a non-empty array of patches"
                         + ("" if isinstance(patches, list) else f", not {type_name(patches)}"))
        out, total = [], 0
        for k, pv in enumerate(patches):
            patch = _read_patch(r, pv, path + ("patches", k))
            total += patch.control_points.shape[0] * patch.control_points.shape[1]
            if total > MAX_PER_SURFACE:
                raise r.fail(path + ("patches", k), f"the patches up to here have {total} control"
                             f" points; at most {MAX_PER_SURFACE} per surface")
            out.append(patch)
        return CompositeSurface(tuple(out))
    return _read_patch(r, v, path)


# ---------------------------------------------------------------- sections

def _read_solid(r: _Reader, v: Any, surfaces: dict[str, Surface]) -> Slab | Closed:
    path = ("solid",)
    if not isinstance(v, dict):
        raise r.fail(path, f"must be an object, not {type_name(v)}")
    kind = v.get("kind")
    if kind is None:
        raise r.fail(path + ("kind",), "required field is missing (\"slab\" or \"closed\")")
    if kind == "slab":
        r.obj(v, path, ("kind", "surface", "base_z"), ())
        s = r.string(v["surface"], path + ("surface",))
        if s not in surfaces:
            raise r.fail(path + ("surface",), f"no surface {s!r} in surfaces")
        z0 = r.number(v["base_z"], path + ("base_z",), -MAX_COORD, MAX_COORD)
        return Slab(surface=s, base_z=z0)
    if kind == "closed":
        r.obj(v, path, ("kind",), ())
        return Closed()
    raise r.fail(path + ("kind",), f"must be \"slab\" or \"closed\", not {kind!r}")


def _uv_in_domain(s: Surface, u: float, v: float) -> bool:
    if isinstance(s, CompositeSurface):
        return s.patch_index(u, v) is not None
    return bool(s.knots_u[0] <= u <= s.knots_u[-1] and s.knots_v[0] <= v <= s.knots_v[-1])


def _read_qr(r: _Reader, v: Any, surfaces: dict[str, Surface], solid: Slab | Closed) -> QRSpec:
    path = ("qr",)
    r.obj(v, path, ("data", "surface", "at"), list(QR_DEFAULTS) + ["embedded"])
    data = r.string(v["data"], path + ("data",))
    if not data:
        raise r.fail(path + ("data",), "must not be empty (1 character at least)")
    ecc = v.get("ecc", "M")
    if ecc not in qrcode.ECC_LEVELS:
        raise r.fail(path + ("ecc",), f"must be one of \"L\", \"M\", \"Q\", \"H\", not {ecc!r}")
    version = v.get("version")
    if version is not None:
        version = r.integer(version, path + ("version",), 1, 40)
    surf = r.string(v["surface"], path + ("surface",))
    if surf not in surfaces:
        raise r.fail(path + ("surface",), f"no surface {surf!r} in surfaces")
    if isinstance(solid, Slab) and surf != solid.surface:
        raise r.fail(path + ("surface",), f"a slab's code goes on the slab's surface"
                     f" {solid.surface!r}, not {surf!r}")

    at_v = v["at"]
    if not isinstance(at_v, dict) or len(at_v) != 1 or next(iter(at_v)) not in ("uv", "point"):
        if isinstance(at_v, dict):
            extra = [k for k in at_v if k not in ("uv", "point")]
            if extra:
                raise r.fail(path + ("at", extra[0]), "unknown key (known: uv, point)")
        raise r.fail(path + ("at",), "must be {\"uv\": [u, v]} or {\"point\": [x, y, z]}, exactly one")
    key, val = next(iter(at_v.items()))
    n = 2 if key == "uv" else 3
    if not isinstance(val, list) or len(val) != n:
        raise r.fail(path + ("at", key), f"must be an array of {n} numbers")
    nums = tuple(r.number(x, path + ("at", key, k)) for k, x in enumerate(val))
    if key == "uv":
        s = surfaces[surf]
        if not _uv_in_domain(s, *nums):
            (u0, u1), (v0, v1) = s.domain if isinstance(s, CompositeSurface) else (
                (float(s.knots_u[0]), float(s.knots_u[-1])), (float(s.knots_v[0]), float(s.knots_v[-1])))
            where = "any patch's knot range" if isinstance(s, CompositeSurface) else "the knot range"
            raise r.fail(path + ("at", "uv"), f"{list(nums)} is outside {where}"
                         f" u in [{u0:g}, {u1:g}], v in [{v0:g}, {v1:g}]")
        at = QRAt(uv=nums)
        center_uv, center_patch = nums, (s.patch_index(*nums) if isinstance(s, CompositeSurface) else 0)
    else:
        for k, x in enumerate(nums):
            if abs(x) > MAX_COORD:
                raise r.fail(path + ("at", "point", k), f"|coordinate| must be <= {MAX_COORD:g} mm")
        at = QRAt(point=nums)
        center_uv, center_patch = None, 0     # found by part_checks.resolve_qr_at

    module_mm = v.get("module_mm")
    if module_mm is not None:
        module_mm = r.number(module_mm, path + ("module_mm",), 0, 100, lo_open=True)
    alpha = r.number(v.get("alpha", 3.0), path + ("alpha",), 0, None, lo_open=True)
    rotate = r.number(v.get("rotate_deg", 0.0), path + ("rotate_deg",), -1e6, 1e6)
    ob_lim = r.number(v.get("ob_lim", 0.15), path + ("ob_lim",), 0, 1, lo_open=True, hi_open=True)
    max_off = r.integer(v.get("max_offsets", 8), path + ("max_offsets",), 1, 1000)
    local_off = r.integer(v.get("local_offsets", 0), path + ("local_offsets",), 0, 1000)
    embedded = v.get("embedded")
    if embedded is not None:
        if not isinstance(embedded, dict):
            raise r.fail(path + ("embedded",), f"must be an object, not {type_name(embedded)}")
        embedded = embedded_from_dict(embedded)

    try:
        symbol_version = qrcode.qr_version(data, ecc, version)
    except QR3DError as e:
        raise e.located(r.file) from None
    return QRSpec(data=data, surface=surf, at=at, ecc=ecc, version=version, module_mm=module_mm,
                  alpha=alpha, rotate_deg=rotate, ob_lim=ob_lim, max_offsets=max_off,
                  local_offsets=local_off, embedded=embedded, symbol_version=symbol_version,
                  center_uv=center_uv, center_patch=center_patch)


# ---------------------------------------------------------------- STEP geometry

FACE_RE = re.compile(r"face:(0|[1-9][0-9]{0,6})")


def _read_step(r: _Reader, doc: dict, base_dir: Path | None):
    """(surfaces, StepSolid, qr document) of a part whose geometry is a STEP
    file: the code's face (qr.surface "face:N", else the face nearest
    qr.at.point) as its one surface, an exact bicubic or higher."""
    from . import brep

    ref = r.string(doc["step"], ("step",))
    if not ref:
        raise r.fail(("step",), "must be the path of a STEP file")
    path = Path(ref) if Path(ref).is_absolute() else (base_dir or Path.cwd()) / ref
    if not path.is_file():
        raise r.fail(("step",), f"no such file: {path}")
    solid = brep.read_step(path)
    qv = doc.get("qr")
    if qv is None:
        return {}, StepSolid(ref, solid), None
    if not isinstance(qv, dict):
        raise r.fail(("qr",), f"must be an object, not {type_name(qv)}")
    n = len(solid.faces)
    embedded = qv.get("embedded") is not None
    at = qv.get("at")
    if "surface" in qv:
        name = r.string(qv["surface"], ("qr", "surface"))
        m = FACE_RE.fullmatch(name)
        if m is None:
            raise r.fail(("qr", "surface"), f"must be \"face:N\" on a STEP part (N from 0 to "
                         f"{n - 1}), not {name!r}")
        face = int(m.group(1))
        if face >= n:
            raise r.fail(("qr", "surface"), f"no face {face}: the solid has {n} faces "
                         f"(face:0 to face:{n - 1})")
    elif isinstance(at, dict) and "uv" in at:
        raise r.fail(("qr", "surface"), "is required with qr.at.uv (parameters name a point on "
                     "one face)")
    elif isinstance(at, dict) and isinstance(at.get("point"), list) and len(at["point"]) == 3:
        point = [r.number(x, ("qr", "at", "point", k)) for k, x in enumerate(at["point"])]
        try:
            face = brep.face_nearest(solid, point)[0]
        except QR3DError as e:
            raise QR3DError(r.file, e.path, e.message) from None
    else:
        raise r.fail(("qr", "at"), "must be {\"point\": [x, y, z]}, or {\"uv\": [u, v]} with "
                     "qr.surface")
    # an embedded code's face is the grooved patch itself (qr3d wrote it bicubic)
    surf = brep.face_bspline(solid.faces[face], min_degree=3)
    key = f"face:{face}"
    return ({key: surf}, StepSolid(ref, solid, face, face if embedded else None),
            dict(qv, surface=key))


def step_document(path: str, *, qr: dict | None, profile: str) -> dict:
    """The part document a bare STEP file stands for (part-format.md: `step`
    set to it, `name` its file name without extension, the given profile,
    `qr` from the command's options; else the code qr3d recorded in it)."""
    from .brep import header_record
    p = Path(path)
    name = re.sub(r"[^A-Za-z0-9._-]", "_", p.stem).lstrip("._-")[:64] or "part"
    try:
        recorded = header_record(p)
    except OSError:
        recorded = None    # read_step says what is wrong with the file
    if qr is not None and recorded is not None:
        raise QR3DError(path, "qr", "the file carries an embedded code already (qr3d's record "
                        "in its header): the code options cannot change it")
    qr = qr if qr is not None else recorded
    doc = {"format": FORMAT, "name": name, "units": "mm", "step": p.name, "profile": profile}
    if qr is not None:
        doc["qr"] = qr
    return doc


# ---------------------------------------------------------------- entry points

TOP_REQUIRED = ("format", "name", "units", "surfaces", "solid", "profile")
STEP_REQUIRED = ("format", "name", "units", "step", "profile")
TOP_OPTIONAL = ("qr", "overrides")


def part_from_dict(doc: dict, *, file: str = "<part>", base_dir: Path | None = None,
                   sets: list[str] | None = None, path: Path | None = None,
                   geometry: bool = True) -> Part:
    """Check a parsed part document and build the Part."""
    r = _Reader(file)
    if not isinstance(doc, dict):
        raise r.fail((), f"the top level must be an object, not {type_name(doc)}")
    # the format first: a file of another kind should say so, not list odd keys
    if "format" not in doc:
        raise r.fail(("format",), f"required field is missing (expected \"{FORMAT}\")")
    if doc["format"] != FORMAT:
        raise r.fail(("format",), f"must be \"{FORMAT}\", not {doc['format']!r}")
    is_step = "step" in doc
    if is_step and ("surfaces" in doc or "solid" in doc):
        raise r.fail(("surfaces" if "surfaces" in doc else "solid",),
                     "a part with a `step` file takes its geometry from it: no surfaces or solid")
    r.obj(doc, (), STEP_REQUIRED if is_step else TOP_REQUIRED, TOP_OPTIONAL)
    name = r.name(doc["name"], ("name",), "name")
    if doc["units"] != "mm":
        raise r.fail(("units",), f"must be \"mm\" (the only unit), not {doc['units']!r}")
    if is_step:
        return _finish(r, doc, *_read_step(r, doc, base_dir), [], file=file, base_dir=base_dir,
                       sets=sets, path=path, geometry=geometry, name=name)

    sv = doc["surfaces"]
    if not isinstance(sv, dict):
        raise r.fail(("surfaces",), f"must be an object (name -> surface), not {type_name(sv)}")
    if not sv:
        raise r.fail(("surfaces",), "must hold at least one surface")
    surfaces: dict[str, Surface] = {}
    for sname, s in sv.items():
        r.name(sname, ("surfaces", sname), "surface name")
        surfaces[sname] = _read_surface(r, s, ("surfaces", sname))

    solid = _read_solid(r, doc["solid"], surfaces)
    warnings: list[str] = []
    if isinstance(solid, Slab):
        unused = [k for k in surfaces if k != solid.surface]
        if unused:
            warnings.append(f"{file}: surfaces.{unused[0]}: not used: a slab is made of its one"
                            f" surface {solid.surface!r}" + (f" ({len(unused)} unused)" if len(unused) > 1 else ""))

    return _finish(r, doc, surfaces, solid, doc.get("qr"), warnings, file=file, base_dir=base_dir,
                   sets=sets, path=path, geometry=geometry, name=name)


def _finish(r: _Reader, doc: dict, surfaces: dict, solid, qv, warnings: list, *, file, base_dir,
            sets, path, geometry, name) -> Part:
    """The qr, the profile and the Part, whatever the geometry came from."""
    qr = None
    if qv is not None:
        qr = _read_qr(r, qv, surfaces, solid)

    prof_ref = r.string(doc["profile"], ("profile",))
    if not prof_ref:
        raise r.fail(("profile",), "must be a profile name or a path")
    overrides = doc.get("overrides", {})
    if not isinstance(overrides, dict):
        raise r.fail(("overrides",), f"must be an object, not {type_name(overrides)}")
    profile = load_profile(prof_ref, base_dir=base_dir, overrides=overrides, sets=sets, source=file)

    part = Part(name=name, units="mm", surfaces=surfaces, solid=solid, qr=qr, profile=profile,
                overrides=overrides, path=path, profile_ref=prof_ref, sets=tuple(sets or ()),
                warnings=tuple(warnings), source=None if file == "<part>" else file)
    return check_part(part) if geometry else part


def read_part(path: str | Path, *, sets: list[str] | None = None, geometry: bool = True) -> Part:
    """Read and check a part file ('-' is stdin; its profile path is then
    relative to the working folder).  geometry=False skips the checks that
    evaluate surfaces (part_checks.check_part)."""
    file = str(path)
    doc = load_json_file(path)
    p = None if file == "-" else Path(path)
    base = Path.cwd() if p is None else p.resolve().parent
    return part_from_dict(doc, file=file, base_dir=base, sets=sets, path=p, geometry=geometry)


def _patch_to_dict(s: BSplineSurface) -> dict:
    return {
        "degree": [int(s.degree[0]), int(s.degree[1])],
        "knots_u": np.asarray(s.knots_u, dtype=float).tolist(),
        "knots_v": np.asarray(s.knots_v, dtype=float).tolist(),
        "control_points": np.asarray(s.control_points, dtype=float).tolist(),
        "weights": None if s.weights is None else np.asarray(s.weights, dtype=float).tolist(),
    }


def surface_to_dict(s: Surface) -> dict:
    if isinstance(s, CompositeSurface):
        return {"patches": [_patch_to_dict(p) for p in s.patches]}
    return _patch_to_dict(s)


def part_to_dict(part: Part) -> dict:
    """The part as a document that read_part accepts again (every qr field
    written out, defaults included; `profile` as originally written)."""
    doc: dict[str, Any] = {
        "format": FORMAT,
        "name": part.name,
        "units": "mm",
    }
    if part.is_step:                    # the STEP file beside the part file holds the geometry
        doc["step"] = part.solid.file
    else:
        doc["surfaces"] = {k: surface_to_dict(s) for k, s in part.surfaces.items()}
        doc["solid"] = ({"kind": "slab", "surface": part.solid.surface, "base_z": part.solid.base_z}
                        if isinstance(part.solid, Slab) else {"kind": "closed"})
    if part.qr is not None:
        q = part.qr
        at = {"uv": list(q.at.uv)} if q.at.uv is not None else {"point": list(q.at.point)}
        doc["qr"] = {"data": q.data, "ecc": q.ecc, "version": q.version, "surface": q.surface,
                     "at": at, "module_mm": q.module_mm, "alpha": q.alpha,
                     "rotate_deg": q.rotate_deg, "ob_lim": q.ob_lim,
                     "max_offsets": q.max_offsets, "local_offsets": q.local_offsets}
        if q.embedded is not None:
            doc["qr"]["embedded"] = embedded_to_dict(q.embedded)
    doc["profile"] = part.profile_ref or part.profile.name
    # the settings the part was made with: a file qr3d writes slices as it was embedded
    doc["overrides"] = overrides_with_sets(part.overrides, part.sets)
    return doc


# ---------------------------------------------------------------- qr.embedded

_EMBEDDED_FIELDS = tuple(f.name for f in dataclasses.fields(EmbeddedCode) if f.name != "extra")


def embedded_from_dict(d: dict) -> EmbeddedCode:
    """The record as written; unknown keys go to `extra` (the record is free-form)."""
    known = {k: d[k] for k in _EMBEDDED_FIELDS if k in d}
    return EmbeddedCode(**known, extra={k: v for k, v in d.items() if k not in known})


def embedded_to_dict(e: EmbeddedCode) -> dict:
    out = {k: _plain(getattr(e, k)) for k in _EMBEDDED_FIELDS if getattr(e, k) is not None}
    out.update(e.extra)
    return out


def _plain(v: Any) -> Any:
    """numpy values as JSON values."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def qr_record(part: Part) -> dict:
    """The `qr` of an embedded STEP part as qr3d records it in the STEP file's
    header (brep.header_record): the code travels with the solid."""
    return part_to_dict(part)["qr"]


def is_step_path(path: str) -> bool:
    return str(path).lower().endswith((".step", ".stp"))


def step_beside(output: str) -> str | None:
    """The STEP file a STEP part's part file `output` refers to (None when
    the output is the STEP file itself)."""
    return None if is_step_path(output) else str(Path(output).with_suffix(".step"))


def part_outputs(part: Part, output: str) -> list[tuple[str, str | bytes]]:
    """(path, contents) of writing the part to `output`: its part file; for a
    STEP part, -o X.step is the solid as STEP with the code recorded in the
    header, and -o X.json that part file and X.step beside it (the geometry)."""
    if not part.is_step:
        if is_step_path(output):
            raise QR3DError(output, None, "a part made of B-spline surfaces is written as a part "
                            "file (.json); STEP out is for parts that came in as STEP")
        return [(output, part_text(part))]
    from .brep import step_bytes
    if output == "-":
        raise QR3DError("-", None, "a STEP part is written to files (-o X.step, or -o X.json "
                        "with X.step beside it), not to stdout")
    beside = step_beside(output)
    if beside is None:
        record = None if part.qr is None else qr_record(part)
        return [(output, step_bytes(part.solid.brep, Path(output).stem, record=record))]
    part = dataclasses.replace(part, solid=dataclasses.replace(part.solid, file=Path(beside).name))
    record = None if part.qr is None else qr_record(part)
    return [(output, part_text(part)),
            (beside, step_bytes(part.solid.brep, Path(beside).stem, record=record))]


def part_text(part: Part) -> str:
    """The part file's text, laid out like the examples."""
    return dumps_pretty(part_to_dict(part))


def write_part(part: Part, path: str | Path) -> None:
    """Write a part file atomically ('-' is stdout)."""
    from .atomic import atomic_write
    atomic_write(path, part_text(part))
