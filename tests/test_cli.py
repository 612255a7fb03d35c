"""The qr3d command: validate, profiles, and a table of bad part files.

Each bad file must give exit status 2, a message on stderr that names the
offending field by its JSON path and says what is wrong, and no traceback.
Part-level mistakes are made from examples/wave.json by JSON-path mutations;
JSON-level ones are raw files in tests/bad_parts/.
"""

import copy
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qr3d_slice.cli import main
from qr3d_slice.commands import COMMANDS

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "examples"
BAD = HERE / "bad_parts"
WAVE = json.loads((EXAMPLES / "wave.json").read_text())
DELETE = object()


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(capsys, argv, path, phrase):
    code, out, err = run(capsys, *argv)
    assert code == 2, (code, out, err)
    assert "Traceback" not in err and "Traceback" not in out
    assert err.startswith("qr3d: error: "), err
    if path is not None:
        assert f": {path}: " in err, err
    assert phrase in err, err
    return err


# ---------------------------------------------------------------- mutations

_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _steps(path: str):
    return [name if name is not None and idx == "" else (int(idx) if idx else name)
            for name, idx in _TOKEN.findall(path)]


def mutate(doc: dict, path: str, value) -> dict:
    """Set (or, with DELETE, remove) the value at a JSON path like a.b[3].c."""
    doc = copy.deepcopy(doc)
    steps = _steps(path)
    node = doc
    for s in steps[:-1]:
        node = node[s]
    if value is DELETE:
        del node[steps[-1]]
    else:
        node[steps[-1]] = value
    return doc


def rename_surface(doc, old, new):
    doc = copy.deepcopy(doc)
    doc["surfaces"][new] = doc["surfaces"].pop(old)
    return doc


N24 = [[1.0] * 24 for _ in range(24)]
BAD_WEIGHTS = [row[:] for row in N24]
BAD_WEIGHTS[2][3] = 0.0
CP = WAVE["surfaces"]["top"]["control_points"]
BIG_ROW = [[0.0, 0.0, 1.0]] * 501

# (JSON path to change, new value, expected path in the message, phrase)
MUTATIONS = [
    ("format", "qr3d-part/2", "format", "must be \"qr3d-part/1\""),
    ("format", DELETE, "format", "required field is missing"),
    ("name", "bad name", "name", "must match"),
    ("name", "a..b", "name", "not contain '..'"),
    ("name", "x" * 65, "name", "must match"),
    ("name", "-lead", "name", "must match"),
    ("name", 7, "name", "must be a string"),
    ("units", "inch", "units", "must be \"mm\""),
    ("colour", "red", "colour", "unknown key"),
    ("surfaces", DELETE, "surfaces", "required field is missing"),
    ("surfaces", {}, "surfaces", "at least one"),
    ("surfaces", [], "surfaces", "must be an object"),
    ("surfaces.top.degree", [3], "surfaces.top.degree", "two integers"),
    ("surfaces.top.degree", 3, "surfaces.top.degree", "two integers"),
    ("surfaces.top.degree[1]", 3.0, "surfaces.top.degree[1]", "must be an integer"),
    ("surfaces.top.degree[0]", True, "surfaces.top.degree[0]", "must be an integer"),
    ("surfaces.top.degree[0]", 6, "surfaces.top.degree[0]", "1..5"),
    ("surfaces.top.degree[1]", 0, "surfaces.top.degree[1]", "1..5"),
    ("surfaces.top.degree", DELETE, "surfaces.top.degree", "required field is missing"),
    ("surfaces.top.knots_u[7]", 0.0, "surfaces.top.knots_u[7]", "non-decreasing"),
    ("surfaces.top.knots_u[3]", 0.01, "surfaces.top.knots_u", "not clamped"),
    ("surfaces.top.knots_u[4]", 0.0, "surfaces.top.knots_u[4]", "not clamped"),
    ("surfaces.top.knots_v[24]", 0.99, "surfaces.top.knots_v", "not clamped"),
    ("surfaces.top.knots_u[7]", 2e6, "surfaces.top.knots_u[7]", "|knot| must be <= 1e+06"),
    ("surfaces.top.knots_u[7]", "0.2", "surfaces.top.knots_u[7]", "must be a number"),
    ("surfaces.top.knots_u[7]", True, "surfaces.top.knots_u[7]", "must be a number, not a boolean"),
    ("surfaces.top.knots_u[7]", None, "surfaces.top.knots_u[7]", "not null"),
    ("surfaces.top.knots_u[27]", DELETE, "surfaces.top.knots_u", "need 24 + 3 + 1 = 28"),
    ("surfaces.top.knots_v", "0 0 0 0 1 1 1 1", "surfaces.top.knots_v", "must be an array"),
    ("surfaces.top.control_points[3][23]", DELETE, "surfaces.top.control_points[3]", "rectangular"),
    ("surfaces.top.control_points[3][4]", [1, 2], "surfaces.top.control_points[3][4]", "point [x, y, z]"),
    ("surfaces.top.control_points[3][4]", 5, "surfaces.top.control_points[3][4]", "point [x, y, z]"),
    ("surfaces.top.control_points[3]", 5, "surfaces.top.control_points[3]", "row of the net"),
    ("surfaces.top.control_points[3][4][2]", "1", "surfaces.top.control_points[3][4][2]", "must be a number"),
    ("surfaces.top.control_points[3][4][2]", None, "surfaces.top.control_points[3][4][2]", "null"),
    ("surfaces.top.control_points[3][4][2]", False, "surfaces.top.control_points[3][4][2]", "boolean"),
    ("surfaces.top.control_points[3][4][2]", 2e5, "surfaces.top.control_points[3][4][2]", "|coordinate|"),
    ("surfaces.top.control_points", [], "surfaces.top.control_points", "must not be empty"),
    ("surfaces.top.control_points", CP[:3], "surfaces.top.control_points", "needs at least 4"),
    ("surfaces.top.control_points", [[[0, 0, 1]]] * 1001, "surfaces.top.control_points", "at most 1000"),
    ("surfaces.top.control_points", [[[0, 0, 1]] * 1001] * 4, "surfaces.top.control_points[0]", "at most 1000"),
    ("surfaces.top.control_points", [BIG_ROW] * 501, "surfaces.top.control_points", "at most 250000"),
    ("surfaces.top.weights", [[1.0]], "surfaces.top.weights", "the control net is 24 x 24"),
    ("surfaces.top.weights", BAD_WEIGHTS, "surfaces.top.weights[2][3]", "[1e-06, 1e+06]"),
    ("surfaces.top.weights", "none", "surfaces.top.weights", "must be an array"),
    ("surfaces.top.extra", 1, "surfaces.top.extra", "unknown key"),
    ("surfaces.top.patches", [], "surfaces.top.degree", "composite surface has only"),
    ("surfaces.top", {"patches": []}, "surfaces.top.patches", "non-empty"),
    ("surfaces.top", {"patches": [{"degree": [3, 3]}]}, "surfaces.top.patches[0].knots_u", "missing"),
    ("surfaces.top", 5, "surfaces.top", "must be an object"),
    ("solid", DELETE, "solid", "required field is missing"),
    ("solid.kind", "cube", "solid.kind", "\"slab\" or \"closed\""),
    ("solid.kind", DELETE, "solid.kind", "missing"),
    ("solid.surface", "nope", "solid.surface", "no surface 'nope'"),
    ("solid.base_z", "0", "solid.base_z", "must be a number"),
    ("solid.base_z", DELETE, "solid.base_z", "missing"),
    ("solid.wall", 1, "solid.wall", "unknown key"),
    ("solid", {"kind": "closed", "surface": "top"}, "solid.surface", "unknown key"),
    ("solid", [], "solid", "must be an object"),
    ("qr.data", "", "qr.data", "must not be empty"),
    ("qr.data", 5, "qr.data", "must be a string"),
    ("qr.data", DELETE, "qr.data", "missing"),
    ("qr.data", "x" * 3000, "qr.data", "do not fit into any QR version"),
    ("qr.version", 1, "qr.data", "smallest version that holds it is 4"),
    ("qr.version", 41, "qr.version", "1..40"),
    ("qr.version", 4.0, "qr.version", "must be an integer"),
    ("qr.ecc", "X", "qr.ecc", "\"L\", \"M\", \"Q\", \"H\""),
    ("qr.ecc", "m", "qr.ecc", "must be one of"),
    ("qr.surface", "nope", "qr.surface", "no surface 'nope'"),
    ("qr.at", {}, "qr.at", "exactly one"),
    ("qr.at", {"uv": [0.5, 0.5], "point": [0, 0, 0]}, "qr.at", "exactly one"),
    ("qr.at", {"uvw": [0.5, 0.5]}, "qr.at.uvw", "unknown key"),
    ("qr.at.uv", [1.5, 0.5], "qr.at.uv", "outside the knot range"),
    ("qr.at.uv", [0.5], "qr.at.uv", "2 numbers"),
    ("qr.at.uv", [0.5, "0.5"], "qr.at.uv[1]", "must be a number"),
    ("qr.at", {"point": [0, 0, 50]}, "qr.at.point", "at most 1 mm"),
    ("qr.module_mm", 0, "qr.module_mm", "(0, 100]"),
    ("qr.module_mm", 101, "qr.module_mm", "(0, 100]"),
    ("qr.alpha", 0, "qr.alpha", "> 0"),
    ("qr.alpha", -1.5, "qr.alpha", "> 0"),
    ("qr.rotate_deg", "90", "qr.rotate_deg", "must be a number"),
    ("qr.ob_lim", 1, "qr.ob_lim", "(0, 1)"),
    ("qr.ob_lim", 0.0, "qr.ob_lim", "(0, 1)"),
    ("qr.max_offsets", 0, "qr.max_offsets", "1..1000"),
    ("qr.max_offsets", 8.0, "qr.max_offsets", "must be an integer"),
    ("qr.local_offsets", -1, "qr.local_offsets", "0..1000"),
    ("qr.local_offsets", 1001, "qr.local_offsets", "0..1000"),
    ("qr.embedded", 5, "qr.embedded", "must be an object"),
    ("qr.colour", "red", "qr.colour", "unknown key"),
    ("qr", [], "qr", "must be an object"),
    ("profile", "nope", "profile", "no bundled profile 'nope'"),
    ("profile", "missing/profile.toml", "profile", "cannot read profile"),
    ("profile", 5, "profile", "must be a string"),
    ("profile", DELETE, "profile", "missing"),
    ("overrides.process", {"layer_height_mm": 0.5}, "overrides.process.layer_height_mm", "(0, 0.4]"),
    ("overrides.process", {"layer_heigth_mm": 0.2}, "overrides.process.layer_heigth_mm", "did you mean"),
    ("overrides.material", {"nozzle_c": 275.5}, "overrides.material.nozzle_c", "must be an integer"),
    ("overrides.material", {"nozzle_c": 290}, "overrides.material.nozzle_c", "max_nozzle_c"),
    ("overrides.colour", {}, "overrides.colour", "unknown profile section"),
    ("overrides", [], "overrides", "must be an object"),
    ("solid.base_z", 10.0, "surfaces.top", "strictly above solid.base_z"),
]


@pytest.mark.parametrize("path, value, where, phrase", MUTATIONS,
                         ids=[f"{m[0]}={str(m[1])[:20]}" for m in MUTATIONS])
def test_bad_part(capsys, tmp_path, path, value, where, phrase):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(mutate(WAVE, path, value)))
    err = assert_refused(capsys, ["validate", f], where, phrase)
    assert str(f) in err


def test_bad_surface_name(capsys, tmp_path):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(rename_surface(WAVE, "top", "the top")))
    assert_refused(capsys, ["validate", f], "surfaces.the top", "surface name")


# (file in tests/bad_parts, expected path, phrase)
RAW_CASES = [
    ("empty.json", "$", "empty file"),
    ("whitespace.json", "$", "empty file"),
    ("not_json.json", "$", "invalid JSON at line 1, column 2"),
    ("trailing_comma.json", "$", "invalid JSON at line 5, column 1"),
    ("truncated.json", "$", "invalid JSON at line 4"),
    ("comment.json", "$", "invalid JSON at line 4, column 3"),
    ("top_array.json", "$", "top level must be a JSON object, not an array"),
    ("top_string.json", "$", "not a string"),
    ("nan.json", "solid.base_z", "NaN is not allowed"),
    ("infinity.json", "qr.alpha", "-Infinity is not allowed"),
    ("overflow.json", "solid.base_z", "overflows a double"),
    ("bigint.json", "overrides.process.perimeters", "overflows a double"),
    ("repeated_key.json", "name", "repeated key 'name'"),
    ("repeated_nested_key.json", "qr.at.uv", "repeated key 'uv'"),
    ("deep.json", "$", "nesting deeper than 64 at line 4"),
    ("bad_utf8.json", "$", "not valid UTF-8 at line 4, column 14"),
]


@pytest.mark.parametrize("name, where, phrase", RAW_CASES, ids=[c[0] for c in RAW_CASES])
def test_bad_raw_file(capsys, name, where, phrase):
    assert_refused(capsys, ["validate", BAD / name], where, phrase)


def test_every_raw_file_is_in_the_table():
    assert {p.name for p in BAD.glob("*.json")} == {c[0] for c in RAW_CASES}


def test_oversize_file_refused_without_reading(capsys, tmp_path):
    f = tmp_path / "huge.json"
    with open(f, "wb") as fh:           # sparse: 60 MB long, nothing written
        fh.truncate(60 * 1000 * 1000)
    t = time.perf_counter()
    assert_refused(capsys, ["validate", f], "$", "larger than 32 MiB")
    assert time.perf_counter() - t < 1.0


def test_oversize_stdin_refused(tmp_path):
    data = b" " * (32 * 1024 * 1024 + 1)
    r = subprocess.run([sys.executable, "-m", "qr3d_slice", "validate", "-"], input=data,
                       cwd=tmp_path, capture_output=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.startswith(b"qr3d: error: -: $: input larger than 32 MiB") and b"Traceback" not in r.stderr


def test_stdin_part(tmp_path):
    # From another folder: the installed package runs, not the source tree.
    r = subprocess.run([sys.executable, "-m", "qr3d_slice", "validate", "-"], cwd=tmp_path,
                       input=(EXAMPLES / "wave.json").read_bytes(), capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert b"33 x 33" in r.stdout


def test_unreadable_and_missing_files(capsys, tmp_path):
    assert_refused(capsys, ["validate", tmp_path / "nope.json"], None, "No such file")
    assert_refused(capsys, ["validate", tmp_path], None, "is a folder")


# ---------------------------------------------------------------- validate, good parts

@pytest.mark.parametrize("name, bits", [
    ("wave", ["version 4", "33 x 33", "1.2 mm (qr.module_mm)", "39.6 mm", "slab"]),
    ("tablet", ["rational", "25 x 25", "30 mm"]),
    ("puck", ["closed", "21 x 21", "projected from qr.at.point"]),
])
def test_validate_examples(capsys, name, bits):
    code, out, err = run(capsys, "validate", EXAMPLES / f"{name}.json")
    assert code == 0, err
    for b in bits:
        assert b in out, out
    assert err == ""
    assert out.rstrip().endswith("ok")


def test_validate_module_from_alpha_and_warning(capsys, tmp_path):
    doc = mutate(WAVE, "qr.module_mm", None)
    doc = mutate(doc, "qr.alpha", 1.5)
    f = tmp_path / "alpha.json"
    f.write_text(json.dumps(doc))
    code, out, err = run(capsys, "validate", f)
    assert code == 0
    assert "0.6 mm (alpha x P_r = 1.5 x 0.4 mm" in out
    assert "qr3d: warning: module size l_m = 0.6 mm is less than 2 x the nozzle" in err


def test_validate_with_set(capsys):
    code, out, err = run(capsys, "validate", EXAMPLES / "wave.json", "--set", "process.layer_height_mm=0.19")
    assert code == 0 and "1 --set" in out
    assert_refused(capsys, ["validate", EXAMPLES / "wave.json", "--set", "process.layer_height_mm=9"],
                   "process.layer_height_mm", "--set")
    assert_refused(capsys, ["validate", EXAMPLES / "wave.json", "--set", "process.raft=yes"],
                   "process.raft", "TOML value")


def test_validate_without_qr_and_embedded(capsys, tmp_path):
    f = tmp_path / "plain.json"
    f.write_text(json.dumps(mutate(WAVE, "qr", DELETE)))
    code, out, _ = run(capsys, "validate", f)
    assert code == 0 and "qr: none" in out
    f.write_text(json.dumps(mutate(WAVE, "qr.embedded", {"depth_mm": 1.2, "by": "qr3d embed"})))
    code, out, _ = run(capsys, "validate", f)
    assert code == 0 and "depth_mm=1.2" in out


def test_relative_profile_path(capsys, tmp_path):
    import importlib.resources
    src = importlib.resources.files("qr3d_slice.profiles") / "zortrax-m200-abs.toml"
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "mine.toml").write_text(src.read_text().replace(
        'name = "zortrax-m200-abs"', 'name = "mine"'))
    f = tmp_path / "rel.json"
    f.write_text(json.dumps(mutate(WAVE, "profile", "profiles/mine.toml")))
    code, out, err = run(capsys, "validate", f)
    assert code == 0, err
    assert "profile: mine from" in out


# ---------------------------------------------------------------- profiles, misc

def test_profiles_list_and_show(capsys):
    code, out, _ = run(capsys, "profiles")
    assert code == 0 and out.startswith("zortrax-m200-abs\t")
    code, out, _ = run(capsys, "profiles", "show", "zortrax-m200-abs", "--set", "process.raft=false")
    assert code == 0
    import tomllib
    body = tomllib.loads(out)
    assert body["process"]["raft"] is False and body["printer"]["nozzle_mm"] == 0.4
    assert_refused(capsys, ["profiles", "show", "nope"], None, "no bundled profile")


def test_usage_errors_exit_2(capsys):
    assert run(capsys)[0] == 2
    assert run(capsys, "bogus")[0] == 2
    assert run(capsys, "validate")[0] == 2
    assert run(capsys, "--version")[0] == 0


def test_commands_table_is_importable():
    from qr3d_slice.cli import command_module
    for name, (help_text, _) in COMMANDS.items():
        mod = command_module(name)
        assert callable(mod.run) and callable(mod.arguments) and help_text


def test_keyboard_interrupt_exits_130(capsys, monkeypatch):
    import qr3d_slice.partfile as part_mod

    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(part_mod, "read_part", boom)
    code, _, err = run(capsys, "validate", EXAMPLES / "wave.json")
    assert code == 130 and "Traceback" not in err


def test_stage_warnings_go_out_as_qr3d_warnings(capsys, monkeypatch):
    import warnings
    import qr3d_slice.commands.validate as validate
    monkeypatch.setattr(validate, "run", lambda args: warnings.warn("a loop was repaired") or 0)
    assert main(["validate", str(EXAMPLES / "wave.json")]) == 0
    err = capsys.readouterr().err
    assert err == "qr3d: warning: a loop was repaired\n"


@pytest.mark.parametrize("tol", ["0", "-1", "nan"])
def test_export_bad_tolerance_is_bad_input(capsys, tmp_path, tol):
    out = tmp_path / "wave.stl"
    assert main(["export", str(EXAMPLES / "wave.json"), "-o", str(out), "--tol", tol]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qr3d: error: argument --tol: must be a chord tolerance in mm > 0")
    assert not out.exists()


def test_export_bad_format_fails_before_any_work(capsys, tmp_path):
    assert main(["export", str(EXAMPLES / "wave.json"), "-o", str(tmp_path / "wave.obj")]) == 2
    assert "unknown export format 'obj'" in capsys.readouterr().err


def test_stdin_part_errors_name_stdin(tmp_path):
    """A geometric error of a part read from stdin is named '-: PATH'."""
    doc = json.loads((EXAMPLES / "wave.json").read_text())
    doc["solid"]["base_z"] = 100.0
    r = subprocess.run([sys.executable, "-m", "qr3d_slice", "validate", "-"], cwd=tmp_path,
                       input=json.dumps(doc).encode(), capture_output=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.startswith(b"qr3d: error: -: surfaces.top: must lie strictly above"), r.stderr
