"""The part reader: examples load, round trip, and each rule is named."""

import json
from pathlib import Path

import numpy as np
import pytest

from qr3d_slice.bspline import BSplineSurface
from qr3d_slice.model import Closed, Slab
from qr3d_slice.partfile import part_to_dict, read_part, write_part

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize("name", ["wave", "tablet", "puck"])
def test_examples_load_and_round_trip(name, tmp_path):
    p = read_part(EXAMPLES / f"{name}.json", geometry=False)
    assert p.name == name
    raw = json.loads((EXAMPLES / f"{name}.json").read_text())
    assert part_to_dict(p) == raw
    out = tmp_path / "again.json"
    write_part(p, out)
    assert part_to_dict(read_part(out, geometry=False)) == raw


def test_wave_types():
    p = read_part(EXAMPLES / "wave.json", geometry=False)
    top = p.surfaces["top"]
    assert isinstance(top, BSplineSurface)
    assert top.degree == (3, 3) and top.control_points.shape == (24, 24, 3)
    assert top.control_points.dtype == np.float64 and top.weights is None
    assert isinstance(p.solid, Slab) and p.solid.base_z == 0.0
    assert p.qr.symbol_version == 4 and p.qr.modules == 33
    assert p.qr.module_size(p.profile) == (1.2, "qr.module_mm")
    assert p.profile.name == "zortrax-m200-abs"


def test_puck_is_closed_tablet_rational():
    assert isinstance(read_part(EXAMPLES / "puck.json", geometry=False).solid, Closed)
    t = read_part(EXAMPLES / "tablet.json", geometry=False).surfaces["top"]
    assert t.weights is not None and t.weights.shape == (9, 9)


def test_composite_and_embedded_round_trip(tmp_path):
    from qr3d_slice.model import CompositeSurface
    from qr3d_slice.partfile import part_from_dict, surface_to_dict
    doc = json.loads((EXAMPLES / "wave.json").read_text())
    top = read_part(EXAMPLES / "wave.json", geometry=False).surfaces["top"]
    halves = top.split(u=[0.5])
    doc["surfaces"]["top"] = {"patches": [surface_to_dict(halves[0][0]), surface_to_dict(halves[1][0])]}
    doc["qr"]["embedded"] = {"depth_mm": 1.2, "offsets": 3, "by": "qr3d embed"}
    doc["qr"]["at"] = {"uv": [0.75, 0.5]}
    p = part_from_dict(doc, file="c.json")
    assert isinstance(p.surfaces["top"], CompositeSurface)
    assert p.qr.center_patch == 1 and p.qr.embedded.extra["offsets"] == 3
    out = tmp_path / "c.json"
    write_part(p, out)
    again = read_part(out)
    assert part_to_dict(again) == part_to_dict(p) == doc


def test_defaults_are_filled_and_written():
    from qr3d_slice.partfile import part_from_dict
    doc = json.loads((EXAMPLES / "wave.json").read_text())
    doc["qr"] = {"data": "HELLO", "surface": "top", "at": {"uv": [0.5, 0.5]}}
    del doc["overrides"]
    p = part_from_dict(doc, geometry=False)
    q = p.qr
    assert (q.ecc, q.version, q.module_mm, q.alpha, q.rotate_deg, q.ob_lim, q.max_offsets,
            q.local_offsets) == ("M", None, None, 3.0, 0.0, 0.15, 8, 0)
    assert q.module_size(p.profile)[0] == pytest.approx(1.2)     # 3 x 0.4 mm
    out = part_to_dict(p)
    assert out["qr"]["alpha"] == 3.0 and out["overrides"] == {}


def test_writer_refuses_nan():
    from qr3d_slice.jsonio import dumps_pretty
    with pytest.raises(ValueError):
        dumps_pretty({"a": [float("nan")]})
