"""Profiles: bundled lookup, overrides, --set, and the checks on each key."""

import tomllib
from pathlib import Path

import pytest

from qr3d_slice.errors import QR3DError
from qr3d_slice.profile import (Profile, list_profiles, load_profile, SECTIONS)
from qr3d_slice.atomic import atomic_write

NAME = "zortrax-m200-abs"


def err(**kw) -> QR3DError:
    with pytest.raises(QR3DError) as ei:
        load_profile(kw.pop("name", NAME), source=kw.pop("source", "part.json"), **kw)
    return ei.value


def test_bundled_profile_loads_through_resources():
    assert NAME in list_profiles()
    p = load_profile(NAME)
    assert isinstance(p, Profile)
    assert p.name == NAME
    assert p.process.layer_height_mm == 0.14
    assert p.printer.resolution_mm == 0.4
    assert p.material.nozzle_c == 275
    assert isinstance(p.printer.bed_x_mm, float)
    assert p.process.layer_heights_offered == (0.09, 0.14, 0.19, 0.29)
    assert p.process.raft is True
    assert p.printer.start_gcode.startswith("G21")


def test_fields_are_exactly_the_toml_keys():
    import importlib.resources
    text = (importlib.resources.files("qr3d_slice.profiles") / f"{NAME}.toml").read_text()
    doc = tomllib.loads(text)
    p = load_profile(NAME)
    assert p.to_dict() == doc
    assert set(SECTIONS) == {k for k, v in doc.items() if isinstance(v, dict)}


def test_to_toml_round_trips():
    p = load_profile(NAME, sets=["printer.model=a \"quoted\" \\ name"])
    assert tomllib.loads(p.to_toml()) == p.to_dict()


def test_overrides_and_sets_apply_in_order():
    p = load_profile(NAME, overrides={"process": {"layer_height_mm": 0.19, "perimeters": 3}},
                     sets=["process.layer_height_mm=0.09", "process.raft=false",
                           "material.name=PLA", "material.nozzle_c = 210"])
    assert p.process.layer_height_mm == 0.09
    assert p.process.perimeters == 3
    assert p.process.raft is False
    assert p.material.name == "PLA"
    assert p.material.nozzle_c == 210
    assert load_profile(NAME, overrides={}).process.layer_height_mm == 0.14


def test_int_is_fine_for_float():
    p = load_profile(NAME, overrides={"printer": {"bed_x_mm": 150}})
    assert p.printer.bed_x_mm == 150.0 and isinstance(p.printer.bed_x_mm, float)


@pytest.mark.parametrize("kw, path, phrase", [
    (dict(overrides={"process": {"layer_heigt_mm": 0.2}}), "overrides.process.layer_heigt_mm", "did you mean"),
    (dict(overrides={"proces": {}}), "overrides.proces", "unknown profile section"),
    (dict(overrides={"name": "x"}), "overrides.name", "cannot be overridden"),
    (dict(overrides={"process": 3}), "overrides.process", "table"),
    (dict(overrides={"process": {"perimeters": 2.0}}), "overrides.process.perimeters", "integer"),
    (dict(overrides={"process": {"perimeters": True}}), "overrides.process.perimeters", "integer"),
    (dict(overrides={"process": {"layer_height_mm": True}}), "overrides.process.layer_height_mm", "number"),
    (dict(overrides={"process": {"raft": 1}}), "overrides.process.raft", "true or false"),
    (dict(overrides={"process": {"layer_heights_offered": [0.1, "x"]}}),
     "overrides.process.layer_heights_offered[1]", "number"),
    (dict(overrides={"process": {"layer_height_mm": 0.5}}), "overrides.process.layer_height_mm", "nozzle"),
    (dict(overrides={"process": {"layer_height_mm": -0.1}}), "overrides.process.layer_height_mm", "(0, 0.4]"),
    (dict(overrides={"material": {"nozzle_c": 300}}), "overrides.material.nozzle_c", "max_nozzle_c"),
    (dict(overrides={"material": {"bed_c": -1}}), "overrides.material.bed_c", "0..110"),
    (dict(overrides={"material": {"bed_c": 111}}), "overrides.material.bed_c", "max_bed_c"),
    (dict(overrides={"process": {"infill_density": 0}}), "overrides.process.infill_density", "(0, 1]"),
    (dict(overrides={"process": {"infill_density": 1.5}}), "overrides.process.infill_density", "(0, 1]"),
    (dict(overrides={"process": {"infill_pattern": "gyroid"}}), "overrides.process.infill_pattern", "rectilinear"),
    (dict(overrides={"printer": {"bed_x_mm": 0}}), "overrides.printer.bed_x_mm", "> 0"),
    (dict(overrides={"process": {"travel_speed_mm_s": 400}}), "overrides.process.travel_speed_mm_s", "feedrate"),
    (dict(sets=["process.layer_height_mm=0.5"]), "process.layer_height_mm", "nozzle"),
    (dict(sets=["process.raft=maybe"]), "process.raft", "TOML value"),
    (dict(sets=["process.nope=1"]), "process.nope", "unknown process setting"),
    (dict(sets=["layer_height_mm=1"]), "layer_height_mm", "section.key=value"),
    (dict(sets=["process.layer_height_mm"]), "process.layer_height_mm", "section.key=value"),
    (dict(sets=["printer.nozzle_mm=inf"]), "printer.nozzle_mm", "finite"),
    (dict(name="no-such-profile"), "profile", "no bundled profile"),
    (dict(name="missing/file.toml"), "profile", "cannot read"),
])
def test_bad_settings_are_named(kw, path, phrase):
    e = err(**kw)
    assert e.path == path, str(e)
    assert phrase in e.message, str(e)
    if "sets" in kw:
        assert e.file == "--set"
    elif "overrides" in kw:
        assert e.file == "part.json"


def test_cross_check_blames_the_dependent_key():
    # a smaller nozzle makes the profile's own layer height too tall
    e = err(sets=["printer.nozzle_mm=0.1"])
    assert e.path == "process.layer_height_mm" and "bundled" in e.file


def _write_profile(tmp_path: Path, mutate) -> Path:
    import importlib.resources
    text = (importlib.resources.files("qr3d_slice.profiles") / f"{NAME}.toml").read_text()
    text = mutate(text)
    f = tmp_path / "sub" / "my.toml"
    f.parent.mkdir(exist_ok=True)
    f.write_text(text)
    return f


def test_profile_file_relative_to_base_dir(tmp_path):
    _write_profile(tmp_path, lambda t: t.replace('name = "zortrax-m200-abs"', 'name = "mine"'))
    p = load_profile("sub/my.toml", base_dir=tmp_path)
    assert p.name == "mine" and p.origin.endswith("my.toml")


@pytest.mark.parametrize("mutate, path, phrase", [
    (lambda t: t.replace("perimeters = 2", "perimeters = 2.5"), "process.perimeters", "integer"),
    (lambda t: t.replace("perimeters = 2\n", ""), "process.perimeters", "missing"),
    (lambda t: "extra = 1\n" + t, "extra", "unknown"),
    (lambda t: t.replace("[material]", "[material]\ncolour = 'red'"), "material.colour", "unknown"),
    (lambda t: t.replace("baud = 250000", "baud = "), "$", "invalid TOML"),
    (lambda t: t.replace("flow = 1.0", "flow = nan"), "material.flow", "finite"),
])
def test_bad_profile_file(tmp_path, mutate, path, phrase):
    f = _write_profile(tmp_path, mutate)
    with pytest.raises(QR3DError) as ei:
        load_profile(str(f))
    assert ei.value.path == path and phrase in ei.value.message, str(ei.value)
    assert ei.value.file == str(f)


def test_error_str_format():
    assert str(QR3DError("a.json", "surfaces.top", "bad")) == "a.json: surfaces.top: bad"
    assert str(QR3DError("just a message")) == "just a message"
    e = QR3DError(None, "x", "m").located("f.json")
    assert str(e) == "f.json: x: m"


def test_atomic_write(tmp_path, capsysbinary):
    f = tmp_path / "out.txt"
    atomic_write(f, "one")
    atomic_write(f, b"two")
    assert f.read_bytes() == b"two"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]   # no temp left behind
    atomic_write("-", "to stdout")
    assert capsysbinary.readouterr().out == b"to stdout"
    with pytest.raises(QR3DError):
        atomic_write(tmp_path / "no" / "such" / "dir.txt", "x")


# ---------------------------------------------------------------- hardware limits (issue 14)

# the printer's settings that protect the machine: overrides / --set may lower, never raise them
LIMITS = ("printer.max_nozzle_c", "printer.max_bed_c",
          "printer.bed_x_mm", "printer.bed_y_mm", "printer.height_mm",
          "printer.max_feedrate_x_mm_s", "printer.max_feedrate_y_mm_s",
          "printer.max_feedrate_z_mm_s", "printer.max_feedrate_e_mm_s",
          "printer.acceleration_mm_s2")


def test_hardware_limits_are_the_printer_keys_that_protect_the_machine():
    from qr3d_slice.profile import HARDWARE_LIMITS
    assert set(HARDWARE_LIMITS) == set(LIMITS)


def test_overrides_cannot_raise_the_nozzle_maximum():
    """Today this loads, and the slicer writes M104 S400."""
    e = err(overrides={"printer": {"max_nozzle_c": 1000}, "material": {"nozzle_c": 400}})
    assert (e.file, e.path) == ("part.json", "overrides.printer.max_nozzle_c")
    assert e.message.startswith("1000 is above the profile's 285 (zortrax-m200-abs.toml (bundled))")
    assert "a user with another printer uses another profile file" in e.message


def test_set_cannot_raise_the_nozzle_maximum():
    e = err(sets=["printer.max_nozzle_c=286"])
    assert (e.file, e.path) == ("--set", "printer.max_nozzle_c")
    assert str(e).startswith("--set: printer.max_nozzle_c: 286 is above the profile's 285")
    assert "a user with another printer uses another profile file" in e.message


@pytest.mark.parametrize("key", LIMITS)
def test_no_hardware_limit_can_be_raised(key):
    section, name = key.split(".")
    value = getattr(load_profile(NAME).printer, name)
    raised = value + 1
    e = err(overrides={section: {name: raised}})
    assert e.path == f"overrides.{key}" and "another profile file" in e.message, str(e)
    e = err(sets=[f"{key}={raised}"])
    assert (e.file, e.path) == ("--set", key) and "another profile file" in e.message, str(e)


@pytest.mark.parametrize("key", LIMITS)
def test_hardware_limits_can_be_lowered_or_kept(key):
    section, name = key.split(".")
    value = getattr(load_profile(NAME).printer, name)
    assert getattr(load_profile(NAME, sets=[f"{key}={value}"]).printer, name) == value
    lower = {"printer.max_nozzle_c": 280, "printer.max_bed_c": 90}.get(key, value * 0.9)
    if isinstance(value, int):
        lower = int(lower)
    p = load_profile(NAME, overrides={section: {name: lower}}, source="part.json")
    assert getattr(p.printer, name) == lower


def test_a_lowered_limit_still_bounds_the_material():
    e = err(overrides={"printer": {"max_nozzle_c": 250}})
    assert e.path == "material.nozzle_c" and "0..250" in e.message


def test_set_may_restore_a_limit_an_override_lowered_but_not_exceed_the_file():
    p = load_profile(NAME, overrides={"printer": {"max_nozzle_c": 250}},
                     sets=["printer.max_nozzle_c=285"], source="part.json")
    assert p.printer.max_nozzle_c == 285
    e = err(overrides={"printer": {"max_nozzle_c": 250}}, sets=["printer.max_nozzle_c=290"])
    assert e.file == "--set"


def test_another_profile_file_may_have_higher_limits(tmp_path):
    f = _write_profile(tmp_path, lambda t: t.replace("max_nozzle_c = 285", "max_nozzle_c = 300"))
    p = load_profile(str(f), sets=["printer.max_nozzle_c=300", "material.nozzle_c=295"])
    assert p.printer.max_nozzle_c == 300 and p.material.nozzle_c == 295
    with pytest.raises(QR3DError) as ei:
        load_profile(str(f), sets=["printer.max_nozzle_c=301"])
    assert f"profile's 300 ({f})" in ei.value.message
