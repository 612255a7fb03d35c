"""Write a part's solid as STL (binary) or 3MF, atomically.

The mesh is the watertight tessellation of solid.build_solid (chord
tolerance `tol`, mm).  Files are written with atomic.atomic_write
(temporary file in the same folder, fsync, os.replace): a reader never sees
half a file, and a failed export leaves the old file in place.

STL goes through trimesh's binary exporter.  3MF goes through trimesh's
exporter when its optional dependency (networkx, for the build graph) is
installed; otherwise through the minimal 3MF core writer below (one object,
one build item, millimetres), which writes the same package layout.
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .errors import QR3DError
from .model import SolidSpec
from .solid import DEFAULT_TOL_MM, Solid, build_solid

FORMATS = ("stl", "3mf")


def _format(path, fmt: str | None) -> str:
    if fmt is None:
        fmt = Path(str(path)).suffix.lower().lstrip(".")
    fmt = fmt.lower().lstrip(".")
    if fmt not in FORMATS:
        raise QR3DError(str(path), None, f"unknown export format {fmt!r}: use .stl or .3mf")
    return fmt


def _trimesh(solid: Solid):
    import trimesh
    return trimesh.Trimesh(vertices=solid.mesh.vertices, faces=solid.mesh.faces, process=False)


def solid_bytes(solid: Solid, fmt: str, name: str = "part") -> bytes:
    """The file contents of the solid in format fmt ("stl" or "3mf")."""
    fmt = _format(f"x.{fmt}", fmt)
    if fmt == "stl":
        from trimesh.exchange.stl import export_stl
        return export_stl(_trimesh(solid))
    try:
        import networkx  # noqa: F401  (trimesh's 3MF exporter needs it)
    except ImportError:
        return threemf_bytes(solid.mesh.vertices, solid.mesh.faces, name)
    from trimesh.exchange.threemf import export_3MF
    return export_3MF(_trimesh(solid))


def export_solid(solid: Solid, path: str | os.PathLike, fmt: str | None = None,
                 name: str | None = None) -> None:
    """Write the solid to path (format from fmt or the file's extension)."""
    fmt = _format(path, fmt)
    name = name or Path(str(path)).stem or "part"
    atomic_write(path, solid_bytes(solid, fmt, name))


def export_format(path, fmt: str | None = None) -> str:
    """The format of an export path ("stl" or "3mf"); QR3DError for another,
    so a command can fail on a bad name before any work."""
    return _format(path, fmt)


def export_part_solid(spec: SolidSpec, out_path: str | os.PathLike, tol: float = DEFAULT_TOL_MM,
                      fmt: str | None = None) -> Solid:
    """Build the solid of spec within chord tolerance tol (mm) and write it
    to out_path (.stl or .3mf).  Returns the Solid (volume, bbox)."""
    fmt = _format(out_path, fmt)         # fail on a bad name before the work
    solid = build_solid(spec, tol)
    export_solid(solid, out_path, fmt)
    return solid


# ---------------------------------------------------------------- 3MF core

_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    '</Types>')
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0"'
    ' Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    '</Relationships>')


def _xml_escape(s: str) -> str:
    return (s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


def threemf_bytes(vertices: np.ndarray, faces: np.ndarray, name: str = "part") -> bytes:
    """A 3MF package (core spec 1.x) holding one mesh object in millimetres."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    buf = io.StringIO()
    buf.write('<?xml version="1.0" encoding="UTF-8"?>\n'
              '<model unit="millimeter" xml:lang="en-US"'
              ' xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
              f'<metadata name="Title">{_xml_escape(name)}</metadata>'
              f'<resources><object id="1" type="model" name="{_xml_escape(name)}"><mesh><vertices>\n')
    np.savetxt(buf, v, fmt='<vertex x="%.9g" y="%.9g" z="%.9g"/>')
    buf.write('</vertices><triangles>\n')
    np.savetxt(buf, f, fmt='<triangle v1="%d" v2="%d" v3="%d"/>')
    buf.write('</triangles></mesh></object></resources>'
              '<build><item objectid="1"/></build></model>\n')
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml", _CONTENT_TYPES)
        z.writestr("_rels/.rels", _RELS)
        z.writestr("3D/3dmodel.model", buf.getvalue())
    return out.getvalue()
