"""`qr3d check` on the examples: they read; too shallow or corrupted codes do
not; the printed (G-code) geometry looks like the surface."""

import json
from pathlib import Path

import numpy as np
import pytest

from qr3d_slice.check.camera import classify_modules
from qr3d_slice.check.decode import check_scene
from qr3d_slice.check.embedded import scene_from_embedding, scene_of_embedded
from qr3d_slice.check.scene import field_geometry, scene_from_gcode
from qr3d_slice.cli import main
from qr3d_slice.embed.report import report_dict
from qr3d_slice.partfile import part_from_dict, part_to_dict
from qr3d_slice.pipeline import embed_code
from support.codes import invert_data_modules

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def example_doc(name: str, **qr) -> dict:
    doc = json.loads((EXAMPLES / f"{name}.json").read_text())
    doc["qr"].update(qr)
    return doc


def example(name: str, sets=None, **qr):
    return part_from_dict(example_doc(name, **qr), file=f"{name}.json", base_dir=EXAMPLES,
                          sets=sets)


def scene_for(part):
    """(Scene, Embedding or None), as `qr3d check` makes them: an embedded
    part from its record, another embedded in memory first."""
    if part.qr.embedded is not None:
        return scene_of_embedded(part), None
    emb = embed_code(part)
    rep = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name, points=False)
    return scene_from_embedding(emb, part.qr.data, name=part.name, report=rep), emb


def embedded_json(emb) -> str:
    return json.dumps(part_to_dict(emb.part))


@pytest.fixture(scope="module")
def checked():
    out = {}
    for name in ("wave", "puck", "tablet"):
        sc, emb = scene_for(example(name))
        out[name] = (sc, emb, check_scene(sc))
    return out


@pytest.mark.parametrize("name", ["wave", "puck", "tablet"])
def test_examples_read_at_their_default_settings(checked, name):
    sc, emb, res = checked[name]
    assert res.readable, [d.line() for d in res.results]
    assert any(d.ok for d in res.results)
    assert not any(d.text not in (None, sc.data) for d in res.results)   # no misreads
    st = res.stats
    assert st["light_mean"] - st["dark_mean"] > 0.3
    # nearly every module on the right side of a mid threshold
    assert st["misread_modules"] <= 0.02 * sc.grid.n ** 2
    assert sc.report["global_offsets"] == emb.grooves.global_offsets


@pytest.fixture(scope="module")
def one_offset_wave():
    """One global offset of l_m (max_offsets 1, ob_lim 0.99 stops there)."""
    return scene_for(example("wave", max_offsets=1, ob_lim=0.99))


def test_one_offset_groove_does_not_read(one_offset_wave):
    sc, emb = one_offset_wave
    assert emb.grooves.global_offsets == 1
    res = check_scene(sc)
    assert not res.readable
    assert not any(d.ok for d in res.results)


def test_forty_percent_of_modules_inverted_does_not_read(monkeypatch, checked):
    """The same wave embedded with 40 % of its data modules inverted."""
    from qr3d_slice.embed import pipeline
    real = pipeline.qr_matrix
    monkeypatch.setattr(pipeline, "qr_matrix",
                        lambda *a, **k: invert_data_modules(real(*a, **k), 0.4))
    part = example("wave")
    sc, emb = scene_for(part)
    assert (emb.grid.matrix != checked["wave"][0].grid.matrix).mean() > 0.25
    res = check_scene(sc)
    assert not res.readable
    assert not any(d.text == part.qr.data for d in res.results)


def test_embedded_file_is_rebuilt_from_its_code_patch(checked):
    """An embedded part (qr.embedded) gives the same field as the embedding."""
    sc, emb, res = checked["puck"]
    doc = json.loads(embedded_json(emb))
    part = part_from_dict(doc, file="puck.embedded.json", base_dir=EXAMPLES, geometry=False)
    sc2, emb2 = scene_for(part)
    assert emb2 is None and sc2.report["global_offsets"] == emb.grooves.global_offsets
    a, b = sc.field, sc2.field
    x0, dx, n = field_geometry(sc.grid)
    xs = x0 + dx * np.arange(n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    ha, hb = a.height(gx, gy), b.height(gx, gy)
    both = np.isfinite(ha) & np.isfinite(hb)
    assert both.sum() > 0.97 * (np.isfinite(ha) | np.isfinite(hb)).sum()   # the puck is a disc
    # (the two lattices are half a sample apart: they differ on the walls only)
    assert np.median(np.abs(ha - hb)[both]) < 1e-3
    res2 = check_scene(sc2)
    assert res2.readable
    assert np.array_equal(classify_modules(res2.rendering.module_mean),
                          classify_modules(res.rendering.module_mean))


def test_cli(tmp_path, checked, capsys):
    sc, emb, _ = checked["puck"]
    path = tmp_path / "puck.embedded.json"
    path.write_text(embedded_json(emb))
    png = tmp_path / "view.png"
    assert main(["check", str(path), "--png", str(png), "--material", "yellow"]) == 0
    out = capsys.readouterr().out
    assert "readable: yes" in out and "contrast:" in out and "Table 1:" in out
    assert "WeChatQRCode: read" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # bad input: exit 2 and a message, no traceback
    assert main(["check", str(path), "--material", "mauve"]) == 2
    assert "qr3d: error:" in capsys.readouterr().err
    assert main(["check", str(path), "--from-gcode", str(tmp_path / "missing.gcode")]) == 2
    assert "qr3d: error:" in capsys.readouterr().err
    nocode = json.loads((EXAMPLES / "puck.json").read_text())
    del nocode["qr"]
    (tmp_path / "nocode.json").write_text(json.dumps(nocode))
    assert main(["check", str(tmp_path / "nocode.json")]) == 2


def test_cli_unreadable_exits_3(tmp_path, capsys, one_offset_wave):
    """(The puck, flat and small, still reads with one offset: the wave does not.)"""
    _, emb = one_offset_wave
    path = tmp_path / "shallow.json"
    path.write_text(embedded_json(emb))
    assert main(["check", str(path)]) == 3
    out = capsys.readouterr().out
    assert "readable: NO" in out and "FAILED" in out


def test_gcode_rendering_agrees_with_the_surface(checked, example_gcode, tmp_path):
    from qr3d_slice.roads import read_roads

    sc = checked["puck"][0]
    gcode = example_gcode("puck")       # `qr3d slice examples/puck.json`'s
    g = scene_from_gcode(sc, read_roads(gcode.read_text()))
    assert g.source == "gcode"
    a, b = check_scene(sc), check_scene(g)
    ca = classify_modules(a.rendering.module_mean)
    cb = classify_modules(b.rendering.module_mean)
    assert (ca == cb).mean() > 0.97
    assert (cb == sc.grid.matrix).mean() > 0.97
    # and the command reads the G-code
    part_file = tmp_path / "puck.json"
    part_file.write_text(json.dumps(example_doc("puck")))
    assert main(["check", str(part_file), "--from-gcode", str(gcode)]) in (0, 3)


def test_embed_until_readable_offsets_past_a_too_shallow_groove():
    """ob_lim 0.99 stops the embedding after 1 offset (unreadable, above);
    the loop offsets on until the picture reads, and the record says so."""
    emb = embed_code(example("wave", max_offsets=6, ob_lim=0.99), until_readable=True)
    sc, _ = scene_for(emb.part)
    assert check_scene(sc).readable
    assert 1 < emb.grooves.global_offsets <= 6
    e = emb.part.qr.embedded
    assert e.global_offsets == emb.grooves.global_offsets
    assert e.max_depth_mm == pytest.approx(emb.grooves.global_offsets * 1.2)
    # the limit is honoured
    from qr3d_slice.errors import QR3DError
    with pytest.raises(QR3DError, match="does not read"):
        embed_code(example("wave", max_offsets=1, ob_lim=0.99), until_readable=True)


@pytest.mark.parametrize("tilt,refused", [(30.0, False), (50.0, True), (90.0, True)])
def test_a_code_on_a_side_is_not_checked_from_the_gcodes_top_view(tilt, refused):
    """--from-gcode sees the print from above; a code on a bottle's side (k
    horizontal) got 'readable: yes' from the surface's own heights, the first
    guess that the top view never corrected.  Past 45 degrees it is refused."""
    from qr3d_slice.check.scene import field_from_roads
    from qr3d_slice.embed.frame import QRFrame
    from qr3d_slice.embed.grid import CodeGrid
    from qr3d_slice.errors import QR3DError
    from qr3d_slice.roads import read_roads
    a = np.radians(tilt)
    frame = QRFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, np.cos(a), -np.sin(a)]),
                    np.array([0, np.sin(a), np.cos(a)]))
    grid = CodeGrid(np.zeros((21, 21), bool), 1.2)
    roads = read_roads("G1 Z0.2 F600\nG1 X-20 Y-20 E1\nG1 X20 Y20 E2\n")
    if refused:
        with pytest.raises(QR3DError, match=f"the code faces {tilt:.0f} degrees away from up"):
            field_from_roads(roads, frame, grid)
    else:
        field_from_roads(roads, frame, grid)      # seen from above: rendered
