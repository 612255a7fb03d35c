"""The check's camera on synthetic codes (height fields built from the matrix)."""

import io
import sys
import types

import numpy as np
import pytest

from qr3d_slice.check.camera import (MATERIALS, classify_modules, field_gradient, material_rgb,
                                     png_bytes, render)
from qr3d_slice.check.decode import check_scene, decode, detectors, verdict
from qr3d_slice.check.scene import Scene, field_from_roads, field_geometry
from qr3d_slice.embed.frame import QRFrame
from qr3d_slice.embed.grid import CodeGrid
from qr3d_slice.embed.height_field import HeightField
from qr3d_slice.embed.obscurance import obscurance
from qr3d_slice.errors import QR3DError
from qr3d_slice.qrcode import qr_matrix
from support.codes import invert_data_modules

DATA = "QR3D CHECK"
LM = 1.2
FRAME = QRFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))


def grooved_field(grid: CodeGrid, depth: float) -> HeightField:
    """A flat top with every dark module a pit `depth` deep (one-sample walls)."""
    x0, dx, n = field_geometry(grid)
    xs = x0 + dx * np.arange(n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    return HeightField(x0, x0, dx, -depth * grid.dark_at(gx, gy))


def scene(matrix=None, depth=4 * LM, data=DATA) -> Scene:
    grid = CodeGrid(qr_matrix(DATA, "M") if matrix is None else matrix, LM)
    return Scene(grid, FRAME, grooved_field(grid, depth), data, 1000.0, 64, "synthetic")


@pytest.fixture(scope="module")
def deep():
    sc = scene()
    return sc, check_scene(sc)


def test_material_colours():
    assert np.allclose(material_rgb(None), 1.0)
    assert np.allclose(material_rgb("Yellow"), MATERIALS["yellow"])
    assert np.allclose(material_rgb("#ff8000"), [1.0, 128 / 255, 0.0])
    for bad in ("mauve", "#12345", "#gggggg"):
        with pytest.raises(QR3DError, match="--material"):
            material_rgb(bad)


def test_minmod_gradient_keeps_walls_off_flat_samples():
    x = np.arange(10.0)
    ramp = np.tile(0.5 * x[:, None], (1, 4))
    gx, gy = field_gradient(ramp, 1.0)
    assert np.allclose(gx[1:-1], 0.5) and np.allclose(gy, 0.0)
    step = np.tile(np.where(x < 5, 0.0, -3.0)[:, None], (1, 4))
    gx, _ = field_gradient(step, 1.0)
    assert np.allclose(gx, 0.0)                        # top and floor stay flat


def test_adaptive_obscurance_matches_tracing_every_pixel(deep):
    sc, res = deep
    r = res.rendering
    ok = np.isfinite(r.w)
    rng = np.random.default_rng(0)
    pick = rng.choice(np.flatnonzero(ok.ravel()), 3000, replace=False)
    hit = r.hit.reshape(-1, 3)[pick]
    fld = sc.field
    gx, gy = field_gradient(fld.heights, fld.dx)
    from scipy.ndimage import map_coordinates
    ci, cj = (hit[:, 0] - fld.x0) / fld.dx, (hit[:, 1] - fld.y0) / fld.dx
    n = np.column_stack([-map_coordinates(gx, [ci, cj], order=1, mode="nearest"),
                         -map_coordinates(gy, [ci, cj], order=1, mode="nearest"),
                         np.ones(len(hit))])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    exact = obscurance(hit, n, fld, d_max=sc.d_max)
    got = r.w.ravel()[pick]
    assert np.abs(got - exact).mean() < 0.005
    assert np.abs(got - exact).max() < 0.1


def test_deep_code_reads_with_positive_contrast(deep):
    sc, res = deep
    assert res.readable
    assert any(d.ok and d.name == "WeChatQRCode" for d in res.results) or "WeChatQRCode" not in detectors()
    st = res.stats
    assert st["contrast"] > 0.1 and st["misread_modules"] == 0
    assert np.array_equal(classify_modules(res.rendering.module_mean), sc.grid.matrix)
    # the picture: 8 px per module over the code and 4 modules of quiet zone
    assert res.rendering.rgb.shape == ((sc.grid.n + 8) * 8, (sc.grid.n + 8) * 8, 3)


def test_rendering_is_reproducible_and_seeded(deep):
    sc, res = deep
    again = render(sc)
    assert np.array_equal(again.rgb, res.rendering.rgb)
    other = render(sc, seed=7)
    assert not np.array_equal(other.rgb, res.rendering.rgb)


def test_shallow_code_does_not_read():
    res = check_scene(scene(depth=0.05 * LM))
    assert not res.readable
    assert not any(d.ok for d in res.results)


def test_forty_percent_inverted_does_not_read():
    grid = CodeGrid(qr_matrix(DATA, "M"), LM)
    res = check_scene(scene(invert_data_modules(grid.matrix, 0.4)))
    assert not res.readable
    assert not any(d.text == DATA for d in res.results)


def test_tilted_view_is_foreshortened_and_still_reads_a_little_off_axis(deep):
    sc, res = deep
    r10 = check_scene(sc, tilt_deg=10.0)
    assert r10.rendering.tilt_deg == 10.0
    # rows: the quiet square's height times cos(tilt), plus the depth seen at sin(tilt)
    h0 = res.rendering.gray.shape[0]
    assert r10.rendering.gray.shape[1] == res.rendering.gray.shape[1]
    assert abs(r10.rendering.gray.shape[0] - (h0 * np.cos(np.radians(10)) + 4 * LM * 8 / LM
                                             * np.sin(np.radians(10)))) <= 2
    assert r10.readable


def test_yellow_is_darker_in_grey_than_white(deep):
    sc, res = deep
    y = render(sc, material="yellow")
    assert y.rgb[..., 2].mean() < 0.3 * res.rendering.rgb[..., 2].mean()
    assert y.gray.mean() < res.rendering.gray.mean()


def test_bad_tilt_and_empty_field():
    sc = scene()
    with pytest.raises(QR3DError, match="tilt"):
        render(sc, tilt_deg=85)
    empty = Scene(sc.grid, FRAME, HeightField(0, 0, 1, np.full((3, 3), np.nan)), DATA, 1000.0)
    with pytest.raises(QR3DError, match="no surface"):
        render(empty)


def test_png_bytes(deep):
    from PIL import Image
    _, res = deep
    im = Image.open(io.BytesIO(png_bytes(res.rendering)))
    assert im.size == res.rendering.rgb.shape[1::-1] and im.mode == "RGB"


def test_verdict_rules():
    from qr3d_slice.check.decode import DetectorResult as D
    rs = [D("a", "x", True), D("b", None, False, "not decoded")]
    assert verdict(rs, "any") and not verdict(rs, "all") and not verdict([], "any")
    assert "misread" in D("c", "y", False, "misread").line()


def test_decode_blank_image_reads_nothing():
    res = decode(np.full((64, 64), 200, np.uint8), DATA)
    assert res and not any(d.ok for d in res)


def test_field_from_roads_maps_machine_to_frame(monkeypatch):
    """With a fake roads module: the printed top of a known height field,
    placed at (100, 50, 0.3) on the machine, comes back in the frame."""
    place = (100.0, 50.0, 0.3)
    grid = CodeGrid(qr_matrix(DATA, "M"), LM)
    truth = grooved_field(grid, 2 * LM)
    # the part: the frame is tilted a little about x, centred at (1, 2, 5)
    a = np.radians(5)
    frame = QRFrame(np.array([1.0, 2.0, 5.0]), np.array([1.0, 0, 0]),
                    np.array([0, np.cos(a), np.sin(a)]), np.array([0, -np.sin(a), np.cos(a)]))

    def top_height(roads, x0, y0, dx, nx, ny):
        # machine raster -> part coords -> frame; the top is the frame field seen along Z
        xs, ys = x0 + dx * np.arange(nx), y0 + dx * np.arange(ny)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        out = np.full(gx.shape, np.nan)
        px, py = gx - place[0], gy - place[1]
        # solve for z: the point (px, py, z) lies on the frame surface (tilt small: iterate)
        z = np.full(gx.shape, 5.0)
        for _ in range(20):
            loc = frame.to_local(np.stack([px, py, z], -1))
            h = truth.height(loc[..., 0], loc[..., 1])
            world = frame.to_world(loc[..., 0], loc[..., 1], np.nan_to_num(h))
            z = np.where(np.isfinite(h), world[..., 2], z)
            out = np.where(np.isfinite(h), z + place[2], np.nan)
        return out

    fake = types.ModuleType("qr3d_slice.roads")
    fake.top_height = top_height
    monkeypatch.setitem(sys.modules, "qr3d_slice.roads", fake)
    roads = types.SimpleNamespace(placement=place)
    got = field_from_roads(roads, frame, grid)
    x0, dx, n = field_geometry(grid)
    assert got.shape == (n, n) and got.x0 == x0
    xs = x0 + dx * np.arange(n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    want = truth.height(gx, gy)
    both = np.isfinite(want) & np.isfinite(got.heights)
    assert both.mean() > 0.9
    # away from the walls (where resampling moves a wall by a fraction of a cell) they agree
    flat = both & (np.abs(want + LM) > 0.9 * LM)
    assert np.median(np.abs(got.heights - want)[flat]) < 1e-3
    assert np.mean(np.abs(got.heights - want)[flat] < 0.05) > 0.95
