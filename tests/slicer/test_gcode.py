"""The G-code writer, read back with the test parser."""

import io
import math
import re

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from support.gcode_parser import parse_gcode
from qr3d_slice.errors import QR3DError
from qr3d_slice.gcode import Placement, place, write_gcode
from qr3d_slice.profile import replace_settings
from qr3d_slice.slicer.toolpaths import build_toolpaths
from support.synthetic_parts import (box_layers, cell_coverage, cylinder_layers, pixels_in,
                             qr_part_layers, stack)

TYPES = {"WALL-OUTER", "WALL-INNER", "SKIN", "FILL", "SUPPORT", "SKIRT"}


@pytest.fixture(scope="module")
def cyl(profile):
    layers = cylinder_layers(profile, 8.0, 2.0, centre=(30.0, -12.0))
    plan = build_toolpaths(layers, profile)
    res = write_gcode(plan, profile, name="cylinder")
    return layers, plan, res, parse_gcode(res.text)


@pytest.fixture(scope="module")
def uncooled(profile):
    """The cylinder without the minimum layer time: every road at its own speed."""
    warm = replace_settings(profile, material={"min_layer_time_s": 0.0})
    layers = cylinder_layers(warm, 8.0, 2.0, centre=(30.0, -12.0))
    res = write_gcode(build_toolpaths(layers, warm), warm, name="cylinder")
    return res, parse_gcode(res.text)


def layer_times(g) -> dict[int, float]:
    """Seconds of each layer, from the writer's ;TIME_ELAPSED: comments."""
    t = [float(c.split(":")[1]) for _, c in g.comments if c.startswith("TIME_ELAPSED:")]
    return dict(zip(g.layers, np.diff([0.0, *t])))


@pytest.fixture(scope="module")
def qr(profile):
    layers, holes, white = qr_part_layers(profile, n=4)
    res = write_gcode(build_toolpaths(layers, profile), profile, name="qr plate")
    return layers, holes, white, res, parse_gcode(res.text)


def filament_area(profile):
    return math.pi * profile.printer.filament_mm ** 2 / 4


def test_header(profile, cyl):
    layers, plan, res, g = cyl
    h = g.header
    assert res.text.startswith(";FLAVOR:Marlin\n")
    assert "\n;Generated with qr3d " in res.text
    assert h["PROFILE"] == profile.name
    assert int(h["LAYER_COUNT"]) == len(layers) + profile.process.raft_layers == len(g.layers)
    assert int(h["TIME"]) == round(res.stats.time_s) and res.stats.time_s > 0
    assert float(h["Filament used"].rstrip("m")) == pytest.approx(g.filament_mm / 1000, abs=1e-4)
    grams = g.filament_mm * filament_area(profile) / 1000 * profile.material.density_g_cm3
    assert res.stats.filament_g == pytest.approx(grams, rel=1e-3)
    segs = g.segments
    xs = [s.x1 for s in segs] + [s.x0 for s in segs]
    assert float(h["MINX"]) == pytest.approx(min(xs), abs=2e-3)
    assert float(h["MAXX"]) == pytest.approx(max(xs), abs=2e-3)
    assert float(h["MAXZ"]) == pytest.approx(max(s.z for s in segs), abs=2e-3)


def test_placement_centres_the_part_on_its_raft(profile, cyl):
    layers, plan, res, g = cyl
    pl = res.placement
    assert (pl.dx, pl.dy) == pytest.approx((100.0 - 30.0, 100.0 + 12.0))
    assert pl.dz == pytest.approx(plan.raft_height)
    assert f";PLACEMENT: {pl.dx:.3f} {pl.dy:.3f} {pl.dz:.3f}" in res.text
    walls = [s for s in g.by_type("WALL-OUTER") if s.layer == 3]
    cx = np.mean([s.x1 for s in walls]), np.mean([s.y1 for s in walls])
    assert cx == pytest.approx((100.0, 100.0), abs=0.05)


def test_everything_inside_the_build_volume(profile, cyl):
    _, _, _, g = cyl
    pr = profile.printer
    pts = [(s.x1, s.y1, s.z) for s in g.segments] + [(t.x1, t.y1, t.z1) for t in g.travels
                                                     if not math.isnan(t.x1)]
    pts = np.array(pts)
    assert (pts >= 0).all()
    assert (pts[:, 0] <= pr.bed_x_mm).all() and (pts[:, 1] <= pr.bed_y_mm).all()
    assert (pts[:, 2] <= pr.height_mm).all()


def test_layer_heights(profile, cyl):
    layers, plan, res, g = cyl
    z = g.layer_z()
    raft_h = plan.raft_height
    assert z[0] == pytest.approx(raft_h + profile.process.first_layer_height_mm, abs=1e-3)
    for a, b in zip(layers, layers[1:]):
        assert z[b.index] - z[a.index] == pytest.approx(b.height, abs=2e-3)
    assert [k for k in g.layers] == sorted(g.layers)
    assert z[-1] == pytest.approx(profile.process.raft_layers * 0.25, abs=1e-3)


def test_extrusion_per_mm(profile, cyl):
    layers, plan, res, g = cyl
    area = filament_area(profile)
    w = profile.process.road_width_mm
    heights = {l.index: l.height for l in layers}
    checked = 0
    for s in g.segments:
        if s.layer is None or s.layer < 0 or s.length < 0.5:
            continue
        expect = w * heights[s.layer] / area * profile.material.flow
        assert s.e / s.length == pytest.approx(expect, rel=0.01), s
        checked += 1
    assert checked > 100
    # raft roads: base roads are wider, all are raft_layer_height thick
    for s in g.segments:
        if s.layer is not None and s.layer < 0 and s.length > 0.5:
            width = s.e / s.length * area / profile.process.raft_layer_height_mm
            assert width == pytest.approx(w, rel=0.01) or width == pytest.approx(2 * w, rel=0.01)


def test_filament_is_the_roads_volume(profile, qr):
    """Every road, gap fill of any width included, pushes w * h * L / A."""
    layers, _, _, res, g = qr
    plan = build_toolpaths(layers, profile)
    volume = sum(r.volume for lt in plan.layers for r in lt.roads)
    assert any(r.widths is not None for lt in plan.layers for r in lt.roads)
    expect = volume / filament_area(profile) * profile.material.flow
    assert g.filament_mm == pytest.approx(expect, rel=1e-4)
    assert res.stats.filament_mm == pytest.approx(expect, rel=1e-9)


def test_heated_before_first_extrusion(profile, cyl):
    _, _, res, g = cyl
    m = profile.material
    first_e = min([s.line for s in g.segments] + [e.line for e in g.e_moves])
    assert g.first("M140") < g.first("M104") < g.first("M190") < g.first("M109") < first_e
    assert all(s.nozzle_reached >= m.min_extrude_c for s in g.segments)
    assert all(e.nozzle_reached >= m.min_extrude_c for e in g.e_moves if e.e > 0)
    assert g.max_nozzle_target == m.nozzle_c <= profile.printer.max_nozzle_c
    assert g.max_bed_target == m.bed_c <= profile.printer.max_bed_c
    assert ("M82", {}) in [(c, w) for _, c, w in g.commands]


def test_types_and_feeds(profile, uncooled):
    _, g = uncooled
    p = profile.process
    types = {s.type for s in g.segments}
    assert types <= TYPES and {"WALL-OUTER", "WALL-INNER", "SKIN", "FILL", "SUPPORT"} <= types
    part0 = [s for s in g.segments if s.layer == 0]
    assert {s.feed for s in part0} == {p.first_layer_speed_mm_s * 60}
    outer5 = {s.feed for s in g.segments if s.layer == 5 and s.type == "WALL-OUTER"}
    assert outer5 == {p.outer_perimeter_speed_mm_s * 60}
    fill5 = {s.feed for s in g.segments if s.layer == 5 and s.type == "FILL"}
    assert fill5 == {p.infill_speed_mm_s * 60}
    assert {t.feed for t in g.travels if t.z0 == t.z1} == {p.travel_speed_mm_s * 60}


def test_small_layers_take_the_minimum_layer_time(profile, cyl, uncooled):
    """The 16 mm cylinder's six sparse-infill layers take 6.3 s at full speed
    (its skins 15 s); slowed, each takes the profile's 10 s, its roads all
    slowed by one factor and its travels not at all."""
    m = profile.material
    _, _, _, g = cyl
    fast_res, fast = uncooled
    slow_t, fast_t = layer_times(g), layer_times(fast)
    slowed = [n for n in g.layers if fast_t[n] < m.min_layer_time_s]
    assert len(slowed) == 6
    for n in g.layers:
        if n in slowed:
            assert slow_t[n] == pytest.approx(m.min_layer_time_s, rel=0.01), n
        else:   # a layer long enough is written as it was (the raft's)
            assert slow_t[n] == pytest.approx(fast_t[n], abs=2e-6), n  # 6 decimals
    for n in slowed:
        ratio = {round(a.feed / b.feed, 2) for a, b in zip(
            [s for s in g.segments if s.layer == n], [s for s in fast.segments if s.layer == n])}
        assert len(ratio) == 1 and ratio.pop() < 0.95, n
        assert {t.feed for t in g.travels if t.layer == n and t.z0 == t.z1} \
            == {profile.process.travel_speed_mm_s * 60}
    assert g.filament_mm == pytest.approx(fast.filament_mm, rel=1e-6)  # the same roads
    assert len(g.segments) == len(fast.segments)


def test_no_road_slower_than_the_minimum_print_speed(profile):
    cold = replace_settings(profile, material={"min_layer_time_s": 600.0,
                                               "min_print_speed_mm_s": 15.0})
    layers = cylinder_layers(cold, 8.0, 1.0, centre=(0.0, 0.0))
    g = parse_gcode(write_gcode(build_toolpaths(layers, cold), cold, name="c").text)
    part = [s for s in g.segments if s.layer is not None and s.layer >= 0]
    assert {s.feed for s in part} == {15.0 * 60}
    assert all(t < 600 for t in layer_times(g).values())   # the floor wins over the time


M73 = re.compile(r"^M73 P(\d+) R(\d+)$", re.M)


def test_m73_progress_at_every_layer(profile, cyl):
    _, _, res, g = cyl
    text = res.text
    marks = [(int(p), int(r)) for p, r in M73.findall(text)]
    assert len(marks) == len(g.layers) + 1 and marks[0][0] == 0 and marks[-1] == (100, 0)
    total = res.stats.time_s
    elapsed = np.cumsum([0.0, *layer_times(g).values()])
    for (p, r), t in zip(marks, elapsed):
        assert p == int(100 * t / total) and r == math.ceil((total - t) / 60)
    # each comes right after its layer's mark and E reset, before any move
    starts = [i for i, line in enumerate(text.splitlines()) if line.startswith(";LAYER:")]
    lines = text.splitlines()
    assert all(M73.match(lines[i + 2]) for i in starts)
    off = replace_settings(profile, printer={"progress_m73": False})
    layers = cylinder_layers(off, 8.0, 1.0, centre=(0.0, 0.0))
    assert "M73" not in write_gcode(build_toolpaths(layers, off), off, name="c").text


def test_fan_off_for_abs_and_on_when_asked(profile):
    layers = box_layers(profile, (6.0, 6.0), 0.6)
    g = parse_gcode(write_gcode(build_toolpaths(layers, profile), profile, name="b").text)
    assert all(s.fan == 0 for s in g.segments) and g.first("M106") is None
    fan = replace_settings(profile, material={"fan_percent": 50})
    g = parse_gcode(write_gcode(build_toolpaths(layers, fan), fan, name="b").text)
    assert {s.fan for s in g.segments if s.layer == 0} == {0}
    assert {s.fan for s in g.segments if s.layer == 2} == {128}


def test_retraction_over_gaps(profile):
    a, b = box(0, 0, 6, 6), box(16, 0, 22, 6)
    layers = stack(profile, 0.6, lambda z: a.union(b))
    g = parse_gcode(write_gcode(build_toolpaths(layers, profile), profile, name="two").text)
    m = profile.material
    gap = [t for t in g.travels if t.layer is not None and t.layer >= 0 and t.length_xy > 8.0]
    assert gap and all(t.retracted for t in gap)
    assert not any(t.retracted for t in g.travels if t.layer == 1 and t.length_xy < 1.0)
    end = next(line for line, c in g.comments if c == "End of Gcode")
    pulls = [e for e in g.e_moves if e.e < 0 and e.layer is not None and e.line < end]
    assert pulls and all(e.e == pytest.approx(-m.retract_mm) for e in pulls)
    assert all(e.feed == m.retract_speed_mm_s * 60 for e in pulls)


def test_z_hop(profile):
    hop = replace_settings(profile, process={"z_hop_mm": 0.4})
    a, b = box(0, 0, 6, 6), box(16, 0, 22, 6)
    layers = stack(hop, 0.6, lambda z: a.union(b))
    g = parse_gcode(write_gcode(build_toolpaths(layers, hop), hop, name="hop").text)
    z = g.layer_z()
    lifted = [t for t in g.travels if t.layer == 2 and t.length_xy > 8.0]
    assert lifted and all(t.z0 == pytest.approx(z[2] + 0.4, abs=1e-3) for t in lifted)


def test_qr_grooves_survive_in_the_gcode(profile, qr):
    layers, holes, white, res, g = qr
    area = filament_area(profile)
    heights = {l.index: l.height for l in layers}
    grooved = [l.index for l in layers if l.region.area < box(*l.region.bounds).area - 1]
    dx, dy = res.placement.dx, res.placement.dy
    for k in grooved:
        roads = []
        for s in g.segments:
            if s.layer != k:
                continue
            width = s.e / s.length * area / heights[k] / profile.material.flow
            line = shapely.linestrings([[s.x0 - dx, s.y0 - dy], [s.x1 - dx, s.y1 - dy]])
            roads.append(line.buffer(width / 2, quad_segs=4))
        covered = shapely.union_all(roads)
        assert all(pixels_in(covered, h, 0.03) == 0 for h in holes), k
        cover = min(cell_coverage(covered, c) for c in white)
        assert cover >= 0.9, (k, cover)


def test_elapsed_time_is_monotonic(cyl):
    _, _, res, g = cyl
    t = [float(c.split(":")[1]) for _, c in g.comments if c.startswith("TIME_ELAPSED:")]
    assert len(t) == len(g.layers)
    assert all(b >= a for a, b in zip(t, t[1:]))
    assert t[-1] == pytest.approx(res.stats.time_s)
    # at least the time of every move at its commanded feed
    lower = sum(s.length / (s.feed / 60) for s in g.segments)
    assert res.stats.time_s > lower


def test_out_of_the_build_volume_writes_nothing(profile):
    layers = box_layers(profile, (195.0, 20.0), 0.6)   # the raft margin makes it 201 mm
    out = io.StringIO()
    with pytest.raises(QR3DError) as ei:
        write_gcode(build_toolpaths(layers, profile), profile, name="big", out=out)
    assert ei.value.path == "printer.bed_x_mm"
    assert out.getvalue() == ""
    plan = build_toolpaths(box_layers(profile, (10.0, 10.0), 0.6), profile)
    with pytest.raises(QR3DError):
        write_gcode(plan, profile, name="off", placement=Placement(-50.0, 0.0, plan.raft_height))
    tall = replace_settings(profile, printer={"height_mm": 1.0})
    with pytest.raises(QR3DError) as ei:
        write_gcode(plan, tall, name="tall")
    assert ei.value.path == "printer.height_mm"


def test_temperature_limits(profile):
    plan = build_toolpaths(box_layers(profile, (10.0, 10.0), 0.6), profile)
    hot = replace_settings(profile, material={"nozzle_c": 300})
    with pytest.raises(QR3DError) as ei:
        write_gcode(plan, hot, name="hot")
    assert ei.value.path == "material.nozzle_c"
    cold = replace_settings(profile, material={"nozzle_c": 150})
    with pytest.raises(QR3DError):
        write_gcode(plan, cold, name="cold")
    bed = replace_settings(profile, material={"bed_c": 120})
    with pytest.raises(QR3DError):
        write_gcode(plan, bed, name="bed")


def test_streams_to_a_file_object(profile):
    plan = build_toolpaths(box_layers(profile, (10.0, 10.0), 0.6), profile)
    out = io.StringIO()
    res = write_gcode(plan, profile, name="s", out=out)
    assert res.text is None and out.getvalue().startswith(";FLAVOR:Marlin")
    assert res.placement == place(plan, profile)
    assert out.getvalue() == write_gcode(plan, profile, name="s").text


def test_end_gcode_and_e_bookkeeping(profile, cyl):
    _, _, res, g = cyl
    lines = res.text.rstrip("\n").splitlines()
    assert lines[-1] == "M84 ; motors off"
    # every retraction is undone before the next extrusion; E restarts at 0
    # each layer (G92 E0), so what is left is the last layer's filament
    last = g.layers[-1]
    pushed = sum(s.e for s in g.segments if s.layer == last)
    assert g.final_e == pytest.approx(pushed - profile.material.retract_mm - 2.0, abs=1e-3)


def test_part_not_at_z0_lands_on_the_raft(profile):
    """Layers in the part's own frame (bottom at z = 7) are placed like any other."""
    from qr3d_slice.slicer.layer import make_layers
    from qr3d_slice.slicer.planes import layer_planes
    planes = layer_planes(profile, 0.6)
    layers = make_layers(planes, [box(0, 0, 8, 8)] * len(planes), z0=7.0)
    res = write_gcode(build_toolpaths(layers, profile), profile, name="high")
    g = parse_gcode(res.text)
    assert res.placement.dz == pytest.approx(0.9 - 7.0)
    assert g.layer_z()[0] == pytest.approx(0.9 + 0.2, abs=1e-3)
    assert g.layer_z()[-3] == pytest.approx(0.25, abs=1e-3)
