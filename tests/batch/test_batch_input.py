"""`qr3d batch`: bad input fails before any work, exit 2, nothing written;
the payload list reader; the manifest's resume rule (no slicing here)."""

import json

import pytest

from qr3d_slice.batch.manifest import Manifest, file_name, slug
from qr3d_slice.batch.payloads import read_rows, resolve_versions
from qr3d_slice.cli import main
from qr3d_slice.errors import QR3DError

LONG = "https://acme.example/p/" + "x" * 40       # > 14 bytes: not in a version-1 code at M


@pytest.mark.parametrize("name,text,extra,phrase", [
    ("empty.txt", "", [], "holds no payloads (an empty list)"),
    ("blank.txt", "\n  \n\n", [], "holds no payloads"),
    ("header.csv", "url,serial\n", [], "a header and no rows"),
    ("long.txt", "SN-1\nSN-2\n" + LONG + "\n", ["--qr-version", "1"],
     "row 3 (line 3): the payload"),
    ("bad.csv", 'url,serial\nSN-1,"A\n', [], "not valid CSV"),
    ("ragged.csv", "url,serial\nSN-1,A\nSN-2,B,C\n", [], "row 2 (line 3): 3 fields, the header has 2"),
    ("cols.csv", "serial,link\nA,SN-1\n", ["--column", "url"], "no column 'url' (columns: serial, link)"),
    ("which.csv", "sku,link\nA,SN-1\n", [], "give --column (columns: sku, link)"),
    ("twice.txt", "SN-1\nSN-2\nSN-1\n", [], "row 3 (line 3): repeats row 1's payload"),
    ("emptycell.csv", "url,serial\nSN-1,A\n,B\n", [], "row 2 (line 3): the payload (url) is empty"),
    ("col.txt", "SN-1\n", ["--column", "url"], "--column picks a column of a CSV"),
    ("nul.txt", "SN-1\nSN\x002\n", [], "line 2: holds a NUL"),
    ("spacing.txt", "SN-1\n", ["--spacing", "4"], "--spacing applies to --plate"),
    # the 30 mm part on a 25 mm bed: refused before the first code is embedded
    ("bed.txt", "SN-1\n", ["--plate", "--set", "printer.bed_x_mm=25"],
     "printer.bed_x_mm: the part is at least 29.6 x 29.6 mm: no room for it on the 25 x 200 mm bed"),
])
def test_bad_lists_fail_before_any_work(name, text, extra, phrase, part, tmp_path, capsys):
    data = tmp_path / name
    data.write_text(text)
    before = sorted(tmp_path.iterdir())
    out = tmp_path / "out"
    assert main(["batch", str(part), "--data", str(data), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qr3d: error: ") and phrase in err and "Traceback" not in err, err
    assert sorted(tmp_path.iterdir()) == before          # no out/, nothing half-written


def test_payload_too_long_for_any_version_names_its_row(part, tmp_path, capsys):
    data = tmp_path / "s.txt"
    data.write_text("SN-1\n\nSN-2\n" + "x" * 3000 + "\n")
    assert main(["batch", str(part), "--data", str(data), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "row 3 (line 4)" in err and "do not fit into any QR version" in err
    assert not (tmp_path / "out").exists()


def test_output_folder_that_is_a_file(part, tmp_path, capsys):
    data = tmp_path / "s.txt"
    data.write_text("SN-1\n")
    out = tmp_path / "out"
    out.write_text("not a folder")
    assert main(["batch", str(part), "--data", str(data), "-o", str(out)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert out.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "part.json", "s.txt"]


def test_the_list_read_is_not_the_manifest_written(part, tmp_path, capsys):
    """The manifest is rewritten as codes finish: a list that is the output folder's
    manifest.csv (a re-run from it) is refused, not read and then replaced."""
    out = tmp_path / "out"
    out.mkdir()
    data = out / "manifest.csv"
    data.write_text("url\nSN-1\n")
    assert main(["batch", str(part), "--data", str(data), "-o", str(out)]) == 2
    assert "manifest.csv: is the data file, which this run reads" in capsys.readouterr().err
    assert data.read_text() == "url\nSN-1\n" and [p.name for p in out.iterdir()] == ["manifest.csv"]


def test_missing_list_and_embedded_part(part, tmp_path, capsys):
    assert main(["batch", str(part), "--data", str(tmp_path / "none.csv"),
                 "-o", str(tmp_path / "out")]) == 2
    assert "cannot read the list of payloads" in capsys.readouterr().err
    doc = json.loads(part.read_text())
    del doc["qr"]
    part.write_text(json.dumps(doc))
    (tmp_path / "s.txt").write_text("SN-1\n")
    assert main(["batch", str(part), "--data", str(tmp_path / "s.txt"),
                 "-o", str(tmp_path / "out")]) == 2
    assert "the part has no QR code" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_reader_rows_lines_and_carried_columns(tmp_path):
    t = tmp_path / "s.txt"
    t.write_text("SN-1\n\n  SN 2  \nSN-3")
    rows, carried = read_rows(str(t))
    assert [(r.row, r.line, r.payload) for r in rows] == [(1, 1, "SN-1"), (2, 3, "  SN 2  "),
                                                        (3, 4, "SN-3")]
    assert carried == []
    c = tmp_path / "s.csv"
    c.write_bytes("\ufeffserial,url,note\nA1,https://x.example/1,\"a, b\"\nA2,https://x.example/2,é\n"
                  .encode("utf-8"))
    rows, carried = read_rows(str(c))                    # "url" is a default column name
    assert carried == ["serial", "note"]
    assert rows[1].payload == "https://x.example/2" and rows[1].carried == {"serial": "A2", "note": "é"}
    assert rows[0].carried["note"] == "a, b"
    v = resolve_versions(str(c), rows, "M", None)
    assert {r.version for r in v} == {2}                 # 19 bytes: version 2 at M
    with pytest.raises(QR3DError, match=r"row 1 \(line 2\)"):
        resolve_versions(str(c), rows, "H", 1)


def test_manifest_resume_rule(tmp_path):
    m = Manifest(tmp_path, "b1", ["serial"], ["WeChatQRCode"])
    name = file_name(7, "https://acme.example/p/SN 7", "ok")
    assert name == "00007-acme.example_p_SN_7.gcode" and slug("://") == "code"
    (tmp_path / name).write_text("G1 X1\n")
    import hashlib
    sha = hashlib.sha256(b"G1 X1\n").hexdigest()
    m.add({"row": 7, "payload": "P7", "columns": {"serial": "S7"}, "file": name, "sha256": sha,
           "status": "ok", "readable": True, "decoders": {"WeChatQRCode": "read"},
           "seconds": {"total": 1.0}})
    m.flush()
    again = Manifest(tmp_path, "b1", ["serial"], ["WeChatQRCode"])
    assert again.load() == []
    assert again.done(7, "P7")
    assert not again.done(7, "P8")                        # another payload in that row
    assert not again.done(6, "P7")
    other = Manifest(tmp_path, "b2", ["serial"], ["WeChatQRCode"])
    other.load()
    assert not other.done(7, "P7")                        # another batch (part, settings)
    (tmp_path / name).write_text("G1 X2\n")
    assert not again.done(7, "P7")                        # the file changed
    csv_text = (tmp_path / "manifest.csv").read_text().splitlines()
    assert csv_text[0].startswith("row,payload,serial,file,sha256,plate,slot,x_mm,y_mm,status,readable,"
                               "check_WeChatQRCode")
    assert csv_text[1].startswith(f"7,P7,S7,{name},{sha},,,,,ok,yes,read")   # no plate
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
