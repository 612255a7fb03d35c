"""`qr3d batch` on a bare STEP part (issue 12 with the STEP issue): the code
placed by --at on the solid's top face, every row's payload grooved into
its own copy, packed on a plate; each code reads from the plate's roads."""

import dataclasses
import json

from support import step_parts as sp

from qr3d_slice.cli import main
from qr3d_slice.roads import read_roads

PAYLOADS = ["SN-1", "SN-22"]

BED = ["--set", "printer.bed_x_mm=110", "--set", "printer.bed_y_mm=45"]   # two 40 x 30 plates


def _reads_step(step, payload, roads, sets):
    """What the detectors read from the roads, the scene built for the STEP
    part with `payload` as its code's data (the batch's own part)."""
    from qr3d_slice.check.decode import check_scene
    from qr3d_slice.check.embedded import scene_of_embedded
    from qr3d_slice.check.scene import scene_from_gcode
    from qr3d_slice.partfile import part_from_dict, step_document
    from qr3d_slice.pipeline import embedded
    qr = {"data": payload, "module_mm": 0.8, "at": {"point": [20.0, 15.0, 6.0]}}
    doc = step_document(str(step), qr=qr, profile="zortrax-m200-abs")
    part = embedded(part_from_dict(doc, file=str(step), base_dir=step.parent, sets=sets))
    res = check_scene(scene_from_gcode(scene_of_embedded(part), roads))
    return {d.text for d in res.results if d.text is not None}


def test_a_step_part_batched_onto_plates(fast, tmp_path, capsys):
    step = sp.write(sp.plate((40.0, 30.0, 6.0)), tmp_path / "plate.step")
    data = tmp_path / "serials.txt"
    data.write_text("\n".join(PAYLOADS) + "\n")
    out = tmp_path / "out"
    assert main(["batch", str(step), "--at", "20,15,6", "--module-mm", "0.8", "--data", str(data),
                 "--plate", "-o", str(out), "--workers", "0", *fast, *BED]) == 0
    capsys.readouterr()
    recs = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert [(r["row"], r["plate"], r["slot"]) for r in recs] == [(1, 1, 0), (2, 1, 1)]
    text = (out / "plate-0001.gcode").read_text()
    for r in recs:
        roads = dataclasses.replace(read_roads(text), placement=tuple(r["placement"]))
        sets = [a for a in fast if a != "--set"]
        assert _reads_step(step, r["payload"], roads, sets) == {r["payload"]}, r["row"]
