"""Bad option values and output paths fail at once, before any work, with
exit status 2, and leave no file behind."""

from pathlib import Path

import pytest

from qr3d_slice.cli import main
from support.parts import EXAMPLES

WAVE = str(EXAMPLES / "wave.json")


@pytest.mark.parametrize("argv,phrase", [
    (["stream", "x.gcode", "--port", "sim://", "--timeout", "inf"], "--timeout: must be a time"),
    (["stream", "x.gcode", "--port", "sim://", "--timeout", "0"], "--timeout: must be a time"),
    (["stream", "x.gcode", "--port", "sim://", "--timeout", "nan"], "--timeout: must be a time"),
    (["stream", "x.gcode", "--port", "sim://", "--baud", "0"], "--baud: must be a baud rate"),
    (["stream", "x.gcode", "--port", "sim://", "--baud", "fast"], "--baud: must be a baud rate"),
    (["stream", "x.gcode", "--port", "sim://", "--resume-from-line", "0"], "--resume-from-line"),
    (["print", WAVE, "--port", "sim://", "--resume-from-line", "-3"], "--resume-from-line"),
    (["export", WAVE, "-o", "w.stl", "--tol", "-1"], "--tol: must be a chord tolerance"),
    (["export", WAVE, "-o", "w.stl", "--tol", "0"], "--tol: must be a chord tolerance"),
    (["check", WAVE, "--tilt", "inf"], "--tilt: must be an angle"),
    (["check", WAVE, "--tilt", "90"], "--tilt: must be an angle"),
    (["check", WAVE, "--seed", "x"], "--seed"),
])
def test_bad_numbers_are_refused_where_parsed(argv, phrase, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("qr3d: error: argument ") and phrase in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv,phrase", [
    (["embed", WAVE, "-o", "e.json", "--stl", "missing/x.stl"], "no folder missing"),
    (["embed", WAVE, "-o", "e.json", "--png", "missing/view"], "no folder missing"),
    (["embed", WAVE, "-o", "e.json", "--report", "e.json"], "two outputs"),
    (["export", WAVE, "-o", "x.obj"], "unknown export format"),
    (["slice", WAVE, "-o", "newdir/"], "ends in a slash"),
    (["slice", WAVE, "-o", "."], "is a folder"),
    (["check", WAVE, "--png", "missing/v.png"], "no folder missing"),
    (["print", WAVE, "--port", "sim://", "--gcode", "missing/p.gcode"], "no folder missing"),
    (["print", WAVE, "--port", "sim://", "--log", "missing/l.log"], "no folder missing"),
])
def test_bad_outputs_fail_before_any_work(argv, phrase, capsys, tmp_path, monkeypatch):
    import qr3d_slice.partfile

    def no_work(*a, **k):
        raise AssertionError("the part was read before the outputs were checked")

    monkeypatch.setattr(qr3d_slice.partfile, "read_part", no_work)
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("qr3d: error: ") and phrase in err
    assert list(tmp_path.iterdir()) == []        # nothing written, not even e.json


def test_no_output_replaces_a_file_the_run_reads(capsys, tmp_path, monkeypatch):
    """The part file, its STEP file, its profile file and a G-code read are never
    written over, by their name or through a link, and nothing is written.
    (`embed rod.step -o rod.json` used to write the embedded solid over rod.step,
    the user's own CAD file: the one output not named on the command line.)"""
    import json
    import shutil

    from support import step_parts
    from support.parts import tag_doc
    monkeypatch.chdir(tmp_path)
    step_parts.write(step_parts.plate(), tmp_path / "rod.step")
    shutil.copy(EXAMPLES.parent / "profiles" / "zortrax-m200-abs.toml", "my.toml")
    doc = tag_doc()
    doc["profile"] = "my.toml"
    Path("tag.json").write_text(json.dumps(doc))
    Path("job.gcode").write_text("G28\n")
    Path("link.json").symlink_to("tag.json")
    Path("link.stl").symlink_to("tag.json")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    cases = [
        (["embed", "rod.step", "--data", "R1", "--at", "30,20,8", "-o", "rod.json"],
         "rod.step: rod.json's embedded solid goes here, but this file is the STEP file"),
        (["embed", "rod.step", "--data", "R1", "--at", "30,20,8", "-o", "rod.step"],
         "rod.step: is the STEP file"),
        (["slice", "tag.json", "-o", "tag.json"], "tag.json: is the part file"),
        (["slice", "tag.json", "-o", "link.json"], "link.json: is the part file"),
        (["export", "tag.json", "-o", "link.stl"], "link.stl: is the part file"),
        (["embed", "tag.json", "-o", "e.json", "--report", "my.toml"],
         "my.toml: is the part's profile file"),
        (["print", "tag.json", "--port", "sim://", "--log", "tag.json"], "is the part file"),
        (["check", "tag.json", "--from-gcode", "job.gcode", "--png", "job.gcode"],
         "job.gcode: is the G-code"),
        (["stream", "job.gcode", "--port", "sim://", "--log", "job.gcode"], "is the G-code"),
        (["stream", "job.gcode", "--port", "sim://", "--profile", "my.toml", "--log", "my.toml"],
         "is the profile file"),
    ]
    for argv, phrase in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert phrase in err and "Traceback" not in err, (argv, err)
        assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before, argv


def test_slice_refuses_start_gcode_beyond_the_printer(capsys, tmp_path):
    """A part's overrides may change the start G-code, not the printer's limits:
    it is checked as the host will check it, where the part is read (before any
    work, so `validate` says it too), and nothing is written."""
    import json
    from support.parts import tag_doc
    doc = tag_doc()
    doc["overrides"] = {"printer": {"start_gcode": "G28\nM104 S400\n"}}
    part = tmp_path / "hot.json"
    part.write_text(json.dumps(doc))
    out = tmp_path / "hot.gcode"
    assert main(["slice", str(part), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "M104 S400: nozzle target 400" in err and "printer.max_nozzle_c" in err
    assert f"{part}: overrides.printer.start_gcode: start G-code: line 2 (file line 2)" in err
    assert not out.exists()
    assert main(["validate", str(part)]) == 2
    assert "overrides.printer.start_gcode: start G-code: line 2" in capsys.readouterr().err
    del doc["overrides"]
    part.write_text(json.dumps(doc))
    assert main(["validate", str(part), "--set", r'printer.start_gcode="G28\nG1 X500"']) == 2
    assert ("--set: printer.start_gcode: start G-code: line 2 (file line 2): G1 X500: the move "
            "ends at X 500 mm") in capsys.readouterr().err
    assert main(["validate", str(part)]) == 0
