"""`qr3d batch --plate`: the codes packed on beds, each plate's G-code holding
each of its parts' codes at the place the manifest says."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from qr3d_slice.batch.plate import Slot, merge, slots
from qr3d_slice.cli import main
from qr3d_slice.roads import read_roads
from support.batch_parts import set_args, small_doc

PAYLOADS = ["SN-1", "SN-22", "SN-333"]
BED = ["--set", "printer.bed_x_mm=90", "--set", "printer.bed_y_mm=50"]   # room for two


def _reads(part_path, payload, roads, fast):
    from qr3d_slice.batch.work import part_with_payload
    from qr3d_slice.check.decode import check_scene
    from qr3d_slice.check.embedded import scene_of_embedded
    from qr3d_slice.check.scene import scene_from_gcode
    from qr3d_slice.partfile import read_part
    from qr3d_slice.pipeline import embedded
    part = embedded(part_with_payload(read_part(part_path, sets=[s for s in fast if s != "--set"]),
                                      payload))
    res = check_scene(scene_from_gcode(scene_of_embedded(part), roads))
    return {d.text for d in res.results if d.text is not None}


@pytest.fixture(scope="module")
def module_part(tmp_path_factory):
    """The batch tests' small part, once for the module."""
    p = tmp_path_factory.mktemp("plate-part") / "part.json"
    p.write_text(json.dumps(small_doc()))
    return p


@pytest.fixture(scope="module")
def plated(module_part, tmp_path_factory):
    """One batch onto plates for the module's tests (none of them changes it)."""
    tmp = tmp_path_factory.mktemp("plated")
    data = tmp / "serials.txt"
    data.write_text("\n".join(PAYLOADS) + "\n")
    out = tmp / "out"
    argv = ["batch", str(module_part), "--data", str(data), "-o", str(out), "--workers", "0",
            "--plate", "--spacing", "4", "--png", *set_args(), *BED]
    assert main(argv) == 0
    recs = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    return out, recs, argv


def test_two_plates_for_three_codes(plated):
    out, recs, _ = plated
    assert [(r["row"], r["plate"], r["slot"]) for r in recs] == [(1, 1, 0), (2, 1, 1), (3, 2, 0)]
    assert sorted(p.name for p in out.iterdir() if p.suffix in (".gcode", ".png")) == [
        "plate-0001.gcode", "plate-0001.png", "plate-0002.gcode", "plate-0002.png"]
    for r in recs:
        assert r["file"] == f"plate-{r['plate']:04d}.gcode" and r["status"] == "ok"
        assert hashlib.sha256((out / r["file"]).read_bytes()).hexdigest() == r["sha256"]
    text = (out / "plate-0001.gcode").read_text()
    assert text.count(";PLATE_PART:") == 2 and "payload 'SN-22'" in text


def test_each_code_reads_where_the_manifest_puts_it(plated, module_part, fast):
    out, recs, _ = plated
    for r in recs:
        roads = dataclasses.replace(read_roads((out / r["file"]).read_text()),
                                    placement=tuple(r["placement"]))
        assert _reads(module_part, r["payload"], roads, fast) == {r["payload"]}, r["row"]
        # its code's centre is on the bed where the manifest says: inside its slot's half
        assert 0 < r["x_mm"] < 90 and 0 < r["y_mm"] < 50
    a, b = recs[0], recs[1]
    assert (a["x_mm"] < 45) and (b["x_mm"] > 45) and a["y_mm"] == pytest.approx(b["y_mm"])


def test_spacing_reaches_the_plate(plated):
    """The two parts' roads on plate 1 are --spacing (4 mm) apart, to the
    width of a road's edge (the footprint is the roads' centrelines)."""
    out, recs, _ = plated
    roads = read_roads((out / "plate-0001.gcode").read_text())
    xs = np.concatenate([roads.x0, roads.x1])
    split = (recs[0]["x_mm"] + recs[1]["x_mm"]) / 2
    gap = xs[xs > split].min() - xs[xs < split].max()
    assert gap == pytest.approx(4.0, abs=0.01)


def test_a_rerun_keeps_the_plates(plated, capsys):
    out, recs, argv = plated
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.suffix == ".gcode"}
    assert main(argv) == 0
    assert "3 of 3 rows are done already" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.suffix == ".gcode"} == before


def test_slots_fill_the_bed_from_the_front_left():
    got = slots((0.0, 0.0, 40.0, 20.0), 200.0, 50.0, 5.0)
    assert len(got) == 4 * 2
    assert [(s.dx, s.dy) for s in got[:2]] == [pytest.approx((12.5, 2.5)), pytest.approx((57.5, 2.5))]
    assert got[4].dy == pytest.approx(27.5)
    with pytest.raises(Exception, match="no room"):
        slots((0.0, 0.0, 210.0, 20.0), 200.0, 50.0, 5.0)


def test_merge_prints_each_layer_of_every_part_in_turn():
    from shapely.geometry import box

    from qr3d_slice.profile import load_profile, replace_settings
    from qr3d_slice.slicer.toolpaths import build_toolpaths
    from support.synthetic_parts import stack
    prof = replace_settings(load_profile("zortrax-m200-abs"), process={"raft": False})
    plan = build_toolpaths(stack(prof, 1.0, lambda z: box(0, 0, 10, 10)), prof)
    places = [Slot(0, 0.0, 0.0), Slot(1, 30.0, 0.0)]
    m = merge([plan, plan], places, z_hop=0.0)
    assert len(m.layers) == len(plan.layers)
    for lt, one in zip(m.layers, plan.layers):
        assert len(lt.roads) == 2 * len(one.roads) and lt.z == one.z
        xs = [r.points[:, 0].mean() for r in lt.roads]
        half = len(one.roads)
        assert max(xs[:half]) < 15 < min(xs[half:])          # the first part, then the second
        hop = [t for t in lt.travels if t.retract and t.start[0] < 15 < t.end[0]]
        assert len(hop) == 1                                  # one retracted travel between them
