"""`qr3d batch` end to end (in this process, `--workers 0`): one G-code per
row, each decoding from its own roads to its own row's payload; a manifest
that matches the files; a batch stopped after two rows resumes and does each
row once."""

import csv
import hashlib
import json

import pytest

import qr3d_slice.batch.run as batch_run
from qr3d_slice.cli import main

PAYLOADS = ["SN-1", "SN-22", "SN-333"]


def _decoded(part_path, payload, gcode_text, fast):
    """What the detectors read from the G-code's own roads, the scene built
    for `payload`'s code (as `qr3d check --from-gcode` does)."""
    from qr3d_slice.batch.work import part_with_payload
    from qr3d_slice.check.decode import check_scene
    from qr3d_slice.check.embedded import scene_of_embedded
    from qr3d_slice.check.scene import scene_from_gcode
    from qr3d_slice.partfile import read_part
    from qr3d_slice.pipeline import embedded
    from qr3d_slice.roads import read_roads
    sets = [s for s in fast if s != "--set"]
    part = embedded(part_with_payload(read_part(part_path, sets=sets), payload))
    res = check_scene(scene_from_gcode(scene_of_embedded(part), read_roads(gcode_text)))
    return res, {d.text for d in res.results if d.text is not None}


def test_batch_stopped_then_resumed_does_each_row_once(part, fast, tmp_path, monkeypatch, capsys):
    data = tmp_path / "serials.csv"
    data.write_text("serial,url,colour\n" + "".join(
        f"S{i},{p},{c}\n" for i, (p, c) in enumerate(zip(PAYLOADS, ["red", "green", "blue"]), 1)))
    out = tmp_path / "out"
    argv = ["batch", str(part), "--data", str(data), "--column", "url", "-o", str(out),
            "--workers", "0", *fast]
    calls = []
    real = batch_run.run_code

    def stop_at_third(src, row, payload, **kw):
        calls.append(row)
        if len(calls) == 3:
            raise KeyboardInterrupt        # Ctrl-C while the third code is being made
        return real(src, row, payload, **kw)

    monkeypatch.setattr(batch_run, "run_code", stop_at_third)
    assert main(argv) == 130
    first = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert [r["row"] for r in first] == [1, 2]            # a true manifest of what is done
    for r in first:
        assert hashlib.sha256((out / r["file"]).read_bytes()).hexdigest() == r["sha256"]
    assert sorted(p.name for p in out.iterdir() if p.suffix == ".gcode") == \
        ["00001-SN-1.gcode", "00002-SN-22.gcode"]

    calls.clear()
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert calls == [3]                                   # only the row not done
    assert "2 of 3 rows are done already" in err and "3/3 rows" in err

    recs = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert [r["row"] for r in recs] == [1, 2, 3] and recs[:2] == first
    with open(out / "manifest.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [t["row"] for t in table] == ["1", "2", "3"]
    gcodes = sorted(p for p in out.iterdir() if p.suffix == ".gcode")
    assert len(gcodes) == 3 and not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    for rec, t, payload in zip(recs, table, PAYLOADS):
        assert rec["payload"] == t["payload"] == payload
        assert rec["columns"] == {"serial": f"S{rec['row']}", "colour": t["colour"]}
        assert rec["status"] == t["status"] == "ok" and rec["readable"] is True
        assert t["sha256"] == rec["sha256"] == hashlib.sha256((out / t["file"]).read_bytes()).hexdigest()
        assert "read" in rec["decoders"].values() and t["check_WeChatQRCode"] in ("read", "not decoded")
        assert rec["seconds"]["total"] > 0 and float(t["total_s"]) > 0
    texts = {}
    for rec in recs:                     # each file, from its own roads, reads its own payload
        res, read = _decoded(part, rec["payload"], (out / rec["file"]).read_text(), fast)
        assert res.readable and read == {rec["payload"]}, (rec["row"], read)
        texts[rec["row"]] = read
    assert len({frozenset(v) for v in texts.values()}) == 3     # none reads another's

    # a third run has nothing to do; a file changed behind its back is made again
    calls.clear()
    assert main(argv) == 0 and calls == []
    (out / recs[1]["file"]).write_text("G28\n")
    assert main(argv) == 0 and calls == [2]
    again = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert [r["row"] for r in again] == [1, 2, 3]
    assert again[1]["sha256"] == recs[1]["sha256"]        # the same G-code as before
