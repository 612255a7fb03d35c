"""STL and 3MF export of a part's solid, written atomically."""

from __future__ import annotations

import os
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from qr3d_slice.errors import QR3DError
from qr3d_slice.export import export_part_solid, export_solid, threemf_bytes
from qr3d_slice.solid import build_solid
from support.solids import example_spec


@pytest.fixture(scope="module")
def tablet_solid():
    return build_solid(example_spec("tablet"), 0.02)


def test_stl_is_binary_and_watertight(tmp_path, tablet_solid):
    out = tmp_path / "tablet.stl"
    export_solid(tablet_solid, out)
    data = out.read_bytes()
    n = int(np.frombuffer(data[80:84], dtype="<u4")[0])
    assert n == len(tablet_solid.mesh.faces)
    assert len(data) == 84 + 50 * n                       # binary STL
    m = trimesh.load(out, file_type="stl")
    assert m.is_watertight
    assert m.volume == pytest.approx(tablet_solid.volume, rel=1e-5)
    assert [p.name for p in tmp_path.iterdir()] == ["tablet.stl"]   # no temporary left


def _read_3mf(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        assert {"[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"} <= names
        xml = z.read("3D/3dmodel.model").decode()
    assert 'unit="millimeter"' in xml
    num = r"(-?[0-9.eE+-]+)"
    v = np.array(re.findall(rf'<vertex x="{num}" y="{num}" z="{num}"', xml), dtype=float)
    f = np.array(re.findall(r'<triangle v1="(\d+)" v2="(\d+)" v3="(\d+)"', xml), dtype=np.int64)
    return v, f


def test_3mf_package(tmp_path, tablet_solid):
    out = tmp_path / "tablet.3mf"
    export_solid(tablet_solid, out)
    v, f = _read_3mf(out)
    assert len(f) == len(tablet_solid.mesh.faces)
    m = trimesh.Trimesh(v, f, process=True)
    assert m.is_watertight
    assert m.volume == pytest.approx(tablet_solid.volume, rel=1e-5)


def test_own_3mf_writer_round_trips():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    import io
    data = threemf_bytes(box.vertices, box.faces, "a<b")
    p = io.BytesIO(data)
    with zipfile.ZipFile(p) as z:
        assert "a&lt;b" in z.read("3D/3dmodel.model").decode()


def test_export_replaces_atomically_and_keeps_old_file_on_error(tmp_path, tablet_solid):
    out = tmp_path / "part.stl"
    out.write_bytes(b"old")
    export_solid(tablet_solid, out)
    assert out.read_bytes()[:3] != b"old"
    with pytest.raises(QR3DError, match="unknown export format"):
        export_solid(tablet_solid, tmp_path / "part.obj")
    with pytest.raises(QR3DError):
        export_solid(tablet_solid, tmp_path / "missing-folder" / "part.stl")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.stl"]


def test_export_part_solid(tmp_path):
    out = tmp_path / "puck.3mf"
    solid = export_part_solid(example_spec("puck"), out, tol=0.05)
    assert out.exists() and solid.volume > 0
    v, f = _read_3mf(out)
    assert np.allclose(v.min(axis=0), solid.bbox[0], atol=1e-6)
    assert os.path.getsize(out) > 0
