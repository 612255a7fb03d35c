"""Every command that takes --set applies it to what it outputs (the worst
bug is an option accepted and ignored).  The embedding used to drop --set:
each part command here starts from a part whose code is not embedded yet."""

import json
import re
import tomllib

import pytest

from printer.protocol_sim import REGISTRY
from qr3d_slice.cli import main
from support.batch_parts import FAST, set_args, small_doc
from support.gcode_parser import parse_gcode
from support.parts import tag_doc, write_doc
from support.sim import executed_texts, job_texts

LAYER = "process.layer_height_mm=0.19"
RESOLUTION = "printer.resolution_mm=0.35"     # l_m = 3 x 0.35 = 1.05 mm (module_mm null)


@pytest.fixture(scope="module")
def tag(tmp_path_factory):
    return write_doc(tag_doc(), tmp_path_factory.mktemp("tag") / "tag.json")


def layer_steps(gcode_text: str) -> set[float]:
    """The heights of the part's layers between the first and the last two
    (the first is the profile's first layer; the top remainder may be split
    over the last two)."""
    prog = parse_gcode(gcode_text)
    z = prog.layer_z()
    part = [z[n] for n in sorted(z) if n >= 0]
    return {round(b - a, 4) for a, b in zip(part[1:-2], part[2:-2])}


def test_validate(tag, capsys):
    assert main(["validate", str(tag), "--set", RESOLUTION]) == 0
    out = capsys.readouterr().out
    assert "module size l_m: 1.05 mm (alpha x P_r = 3 x 0.35 mm" in out
    assert "and 1 --set" in out


def test_profiles_show(capsys):
    assert main(["profiles", "show", "zortrax-m200-abs", "--set", LAYER]) == 0
    text = capsys.readouterr().out
    assert tomllib.loads(text)["process"]["layer_height_mm"] == 0.19


def test_embed(tag, tmp_path, capsys):
    out = tmp_path / "tag.embedded.json"
    assert main(["embed", str(tag), "-o", str(out), "--set", RESOLUTION]) == 0
    capsys.readouterr()
    doc = json.loads(out.read_text())
    assert doc["qr"]["embedded"]["module_mm"] == pytest.approx(1.05)
    # the file records the settings it was embedded with, so it slices with them
    assert doc["overrides"] == {"printer": {"resolution_mm": 0.35}}


def test_check(tag, capsys):
    assert main(["check", str(tag), "--set", RESOLUTION]) in (0, 3)
    out = capsys.readouterr().out
    assert "21x21 modules of 1.05 mm" in out


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The batch tests' small part: the slices below look only at layer heights."""
    return write_doc(small_doc(), tmp_path_factory.mktemp("small") / "small.json")


COARSE = [s for s in FAST if not s.startswith("process.layer_height_mm=")]


@pytest.fixture(scope="module")
def sliced(small, tmp_path_factory):
    out = tmp_path_factory.mktemp("slice") / "small.gcode"
    assert main(["slice", str(small), "-o", str(out), "--set", LAYER, *set_args(COARSE)]) == 0
    return out.read_text()


def test_slice(sliced):
    assert re.search(r"^;Layer height: 0.19$", sliced, re.M)
    assert layer_steps(sliced) == {0.19}


def test_slice_without_set_keeps_the_profile(small, tmp_path, capsys):
    out = tmp_path / "plain.gcode"
    assert main(["slice", str(small), "-o", str(out)]) == 0
    capsys.readouterr()
    assert layer_steps(out.read_text()) == {0.14}


def test_export(tag, tmp_path, capsys):
    """--set printer.resolution_mm changes the module size, so the grooves."""
    import trimesh
    vol = {}
    for sets in ([], ["--set", "printer.resolution_mm=0.5"]):
        out = tmp_path / f"tag{len(sets)}.stl"
        assert main(["export", str(tag), "-o", str(out), "--tol", "0.05", *sets]) == 0
        vol[len(sets)] = trimesh.load(out).volume
    capsys.readouterr()
    # modules of 1.5 mm instead of 1.2 mm groove deeper (one offset of l_m)
    # and wider: less material is left
    assert vol[2] < vol[0] - 50.0


def test_print(small, tmp_path, capsys):
    # coarse, 0.29 mm layers: a short print
    kept = tmp_path / "kept.gcode"
    name = "set-print"
    assert "process.layer_height_mm=0.29" in FAST
    assert main(["print", str(small), "--port", f"sim://?boot=0.01&name={name}",
                 "--gcode", str(kept), *set_args(FAST)]) == 0
    capsys.readouterr()
    assert layer_steps(kept.read_text()) == {0.29}
    # what the printer ran is that G-code, line for line
    assert executed_texts(REGISTRY[name]) == job_texts(kept.read_text().splitlines())
