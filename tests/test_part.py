"""The part reader: examples load, round trip, and each rule is named."""

import json
from pathlib import Path

import numpy as np
import pytest

from qr3d_slice.bspline import BSplineSurface
from qr3d_slice.part import (Closed, Slab, part_to_dict, read_part, write_part)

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
