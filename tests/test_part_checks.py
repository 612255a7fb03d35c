"""Geometric rules: slabs (above base_z, height field, up), closed shells
(edges meet whole, one shell, outward), composite surfaces, qr.at.point."""

import copy
import json
from pathlib import Path

import pytest

from qr3d_slice.errors import QR3DError
from qr3d_slice.partfile import part_from_dict, surface_to_dict

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
_CACHE: dict[str, dict] = {}


def load(name: str) -> dict:
    if name not in _CACHE:
        _CACHE[name] = json.loads((EXAMPLES / f"{name}.json").read_text())
    return copy.deepcopy(_CACHE[name])


def read(doc: dict):
    return part_from_dict(doc, file="t.json")


def error(doc: dict) -> QR3DError:
    with pytest.raises(QR3DError) as ei:
        read(doc)
    return ei.value


def reverse_v(surface: dict) -> None:
    surface["control_points"] = [row[::-1] for row in surface["control_points"]]
    if surface.get("weights"):
        surface["weights"] = [row[::-1] for row in surface["weights"]]
    k = surface["knots_v"]
    surface["knots_v"] = [k[0] + k[-1] - x for x in k[::-1]]


@pytest.mark.parametrize("name", ["wave", "tablet", "puck"])
def test_examples_pass(name):
    read(load(name))


def test_slab_below_base():
    d = load("wave")
    d["solid"]["base_z"] = 9.5
    e = error(d)
    assert e.path == "surfaces.top" and "strictly above solid.base_z" in e.message


def test_slab_flipped():
    d = load("wave")
    reverse_v(d["surfaces"]["top"])
    e = error(d)
    assert e.path == "surfaces.top" and "flipped" in e.message


def test_slab_not_a_height_field():
    d = load("wave")
    for pt in d["surfaces"]["top"]["control_points"][12]:
        pt[0] = -30.0          # one row of the net folded back over its neighbours
    e = error(d)
    assert e.path == "surfaces.top" and "not a height field" in e.message


def test_slab_overhanging_boundary_is_not_one_to_one():
    # the footprint's boundary crosses itself although no normal points down:
    # pull the last row of the net back across the first one
    d = load("wave")
    for pt in d["surfaces"]["top"]["control_points"][-1]:
        pt[0] = -45.0
        pt[1] = -pt[1]
    e = error(d)
    assert e.path == "surfaces.top" and ("height field" in e.message or "flipped" in e.message)


def test_closed_open_shell():
    d = load("puck")
    del d["surfaces"]["bottom"]
    e = error(d)
    assert e.path == "surfaces.side" and "not closed" in e.message


def test_closed_gap_is_measured():
    d = load("puck")
    d["surfaces"]["side"]["control_points"][0][5][2] += 0.01
    e = error(d)
    assert "not closed" in e.message and "mm away" in e.message


def test_closed_one_surface_inward():
    d = load("puck")
    reverse_v(d["surfaces"]["bottom"])
    e = error(d)
    assert e.path == "surfaces.bottom" and "points into the solid" in e.message


def test_closed_all_inward():
    d = load("puck")
    for s in d["surfaces"].values():
        reverse_v(s)
    e = error(d)
    assert e.path == "surfaces" and "every surface" in e.message


def test_closed_two_shells():
    d = load("puck")
    twin = copy.deepcopy(d["surfaces"])
    for name, s in twin.items():
        for row in s["control_points"]:
            for pt in row:
                pt[0] += 100.0
        d["surfaces"][name + "2"] = s
    e = error(d)
    assert "one shell" in e.message


def test_closed_internal_points_do_not_matter():
    d = load("puck")
    d["surfaces"]["side"]["control_points"][2][5][2] += 0.5
    read(d)


def _five_patches(surf, along_first, a=0.4, b=0.6):
    """The paper's 5-patch split: two full strips and three in between."""
    if along_first:
        left = surf.split(u=[a])[0][0]
        right = surf.split(u=[b])[1][0]
        mid = surf.split(u=[a, b])[1][0].split(v=[a, b])[0]
    else:
        left = surf.split(v=[a])[0][0]
        right = surf.split(v=[b])[0][1]
        mid = [row[0] for row in surf.split(v=[a, b])[0][1].split(u=[a, b])]
    return {"patches": [surface_to_dict(p) for p in [left, *mid, right]]}


def test_composite_slab_passes_and_gap_fails():
    d = load("wave")
    top = part_from_dict(d, geometry=False).surfaces["top"]
    d["surfaces"]["top"] = _five_patches(top, True)
    p = read(d)
    assert len(p.surfaces["top"].patches) == 5
    d["surfaces"]["top"]["patches"][2]["control_points"][0][0][2] += 1.0
    e = error(d)
    assert e.path.startswith("surfaces.top.patches[") and "edge to edge" in e.message


def test_composite_closed_t_junction_allowed():
    d = load("puck")
    top = part_from_dict(d, geometry=False).surfaces["top"]
    d["surfaces"]["top"] = _five_patches(top, False)
    d["qr"]["at"] = {"uv": [0.5, 0.5]}
    p = read(d)
    assert p.qr.center_patch == 2
    # one patch turned inside out is named
    reverse_v(d["surfaces"]["top"]["patches"][3])
    e = error(d)
    assert e.path == "surfaces.top.patches[3]" and "into the solid" in e.message


def test_qr_at_point_projects_within_1mm():
    d = load("puck")
    d["qr"]["at"] = {"point": [3.0, 2.0, 15.5]}
    p = read(d)
    u, v = p.qr.center_uv
    assert 0 < u < 1
    d["qr"]["at"] = {"point": [0.0, 0.0, 17.0]}
    e = error(d)
    assert e.path == "qr.at.point" and "2 mm" in e.message
