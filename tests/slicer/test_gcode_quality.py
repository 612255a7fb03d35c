"""G-code an expert would accept (issue 16), checked on the G-code itself:

* no extrusion segment shorter than 0.1 mm whose points could be merged
  within the merge tolerance (5 um), i.e. short segments only at real
  corners (and at width changes of gap fill, or as a whole short road);
* E bounded per layer: ``G92 E0`` at every layer, E never above that
  layer's filament + a retraction;
* the walls' seams aligned layer to layer, at the rear, outside the code's
  square where the loop leaves it;
* retractions only where a travel leaves the part: a retracted travel's
  straight line leaves the layer's region (and no combed way was found),
  an unretracted long travel stays in it, combed round the grooves.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon, box

from qr3d_slice.gcode import write_gcode
from qr3d_slice.roads import read_roads
from qr3d_slice.slicer import paths
from qr3d_slice.slicer.layer import Feature, Road, Travel
from qr3d_slice.slicer.toolpaths import build_toolpaths
from support.gcode_parser import parse_gcode
from support.synthetic_parts import (MODULE, box_layers, cylinder_layers, grooved_layers,
                                     random_modules, stack)

SHORT = 0.1          # mm: "short" extrusion segment
ROUNDING = 0.002     # mm: what 3-decimal coordinates can move a vertex's deviation


# ---------------------------------------------------------------- helpers

def unmergeable_short(roads, short=SHORT, tol=paths.MERGE_TOL - ROUNDING):
    """(short, unexplained): boolean masks over the roads read back from
    G-code.  A short segment is explained when one of its ends is a real
    corner -- a vertex farther than ``tol`` from the chord of its
    neighbours, or where the width changes -- or it is a whole road."""
    line = roads.line
    n = len(line)
    cont = np.zeros(n, dtype=bool)          # segment k continues segment k - 1
    cont[1:] = (line[1:] == line[:-1] + 1) & (roads.feature[1:] == roads.feature[:-1])
    ax, ay, bx, by = roads.x0[:-1], roads.y0[:-1], roads.x1[1:], roads.y1[1:]
    px, py = roads.x0[1:], roads.y0[1:]
    chord = np.hypot(bx - ax, by - ay)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.abs((bx - ax) * (py - ay) - (by - ay) * (px - ax)) / chord
    h = np.where(chord > 1e-9, h, np.hypot(px - ax, py - ay))
    width = roads.e / roads.length
    same_width = np.isclose(width[1:], width[:-1], rtol=0.02)
    free = np.zeros(n + 1, dtype=bool)      # free[k]: the vertex starting segment k merges away
    free[1:n] = cont[1:] & (h <= tol) & same_width
    has_next = np.append(cont[1:], False)
    start_free = free[:n] | ~cont
    end_free = free[1:] | ~has_next
    is_short = roads.length < short
    whole = ~cont & ~has_next
    return is_short, is_short & start_free & end_free & ~whole


def outer_loops(g, layer_min=0):
    """WALL-OUTER loops per layer: runs of consecutive G1 lines, [(seam, points)]."""
    out: dict[int, list] = {}
    cur = None
    for s in g.segments:
        if s.type != "WALL-OUTER" or s.layer is None or s.layer < layer_min:
            cur = None
            continue
        if cur is not None and s.line == cur[0] + 1:
            cur[0] = s.line
            cur[1].append((s.x1, s.y1))
        else:
            cur = [s.line, [(s.x0, s.y0), (s.x1, s.y1)]]
            out.setdefault(s.layer, []).append(cur)
    return {k: [(np.array(p[0]), np.array(p)) for _, p in v] for k, v in out.items()}


def gcode_of(layers, profile, **kw):
    plan = build_toolpaths(layers, profile, **kw)
    res = write_gcode(plan, profile, name="q")
    return plan, res, parse_gcode(res.text)


@pytest.fixture(scope="module")
def code_plate(profile):
    """A QR-like plate: 13 x 13 random modules grooved into its top."""
    region, holes, white = random_modules(13, seed=2)
    layers = grooved_layers(profile, region)
    square = box(2 * MODULE, 2 * MODULE, 15 * MODULE, 15 * MODULE)
    plan, res, g = gcode_of(layers, profile, avoid=square)
    return layers, square, plan, res, g


@pytest.fixture(scope="module")
def blob(profile):
    """Curved outlines (1 um chords) that change from layer to layer."""
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)

    def region_at(z):
        r = 8 + 1.5 * np.sin(3 * t + 0.3 * z) + 0.4 * np.cos(7 * t)
        return Polygon(np.stack([r * np.cos(t), r * np.sin(t)], axis=1)).difference(
            box(-1.5, -1.5, 1.5, 1.5))

    layers = stack(profile, 1.2, region_at)
    return layers, gcode_of(layers, profile)


# ---------------------------------------------------------------- merging

def test_merge_keeps_every_point_within_the_tolerance():
    rng = np.random.default_rng(0)
    t = np.linspace(0, np.pi, 3000)
    arc = np.stack([10 * np.cos(t), 10 * np.sin(t)], axis=1)
    noisy = np.stack([np.linspace(0, 5, 500), rng.uniform(-0.002, 0.002, 500)], axis=1)
    ring = np.vstack([arc, arc[:1]])
    line_out, ring_out, noisy_out = paths.simplify_paths([arc, ring, noisy], [False, True, False])
    assert len(noisy_out) == 2                          # within +-2 um of a line: one segment
    assert len(line_out) < 100 and len(ring_out) < 100  # a 10 mm half circle at 5 um: 50 chords at best
    for orig, new in ((arc, line_out), (ring, ring_out), (noisy, noisy_out)):
        d = shapely.distance(LineString(new), shapely.points(orig))
        assert d.max() <= paths.MERGE_TOL + 1e-9
    np.testing.assert_allclose(line_out[[0, -1]], arc[[0, -1]])   # open ends stay
    np.testing.assert_allclose(ring_out[0], ring_out[-1])          # a loop stays closed


@pytest.mark.parametrize("which", ["blob", "code_plate"])
def test_short_segments_only_at_real_corners(which, request):
    fx = request.getfixturevalue(which)
    res = fx[1][1] if which == "blob" else fx[3]
    roads = read_roads(res.text)
    short, bad = unmergeable_short(roads)
    assert len(roads) > 1000
    assert bad.sum() <= max(2, 1e-4 * len(roads)), (
        f"{bad.sum()} of {short.sum()} short segments could merge; lines "
        f"{roads.line[bad][:10].tolist()}")
    if which == "blob":   # 1 um chords in: a few per cent short ones out, at the sharp bends
        assert short.mean() < 0.05, short.mean()


def test_gap_fill_widths_change_at_most_every_piece(code_plate):
    """Gap fill follows its gap's width, but not in 0.08 mm steps."""
    _, _, plan, _, _ = code_plate
    gaps = [r for lt in plan.layers for r in lt.roads if r.widths is not None]
    assert gaps
    for r in gaps:
        d = np.diff(r.points, axis=0)
        seg = np.hypot(*d.T)
        change = np.flatnonzero(np.diff(r.widths) != 0)      # between segment k and k + 1
        turn = np.abs(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]) > 1e-9
        straight = change[~turn[change]]
        # a width change on a straight run: both pieces are whole samples of >= 0.1 mm
        assert (seg[straight] >= SHORT).all() and (seg[straight + 1] >= SHORT).all()


# ---------------------------------------------------------------- E

def test_e_restarts_at_every_layer(profile, code_plate):
    _, _, plan, res, g = code_plate
    lines = res.text.splitlines()
    starts = [i for i, ln in enumerate(lines) if ln.startswith(";LAYER:")]
    assert len(starts) == len(plan.layers)
    assert all(lines[i + 1] == "G92 E0" for i in starts)
    e_words = re.compile(r"\bE(-?\d+\.?\d*)")
    bounds = starts[1:] + [len(lines)]
    for a, b, number in zip(starts, bounds, g.layers):
        es = [float(v) for ln in lines[a:b] for v in e_words.findall(ln.split(";")[0])]
        pushed = sum(s.e for s in g.segments if s.layer == number)
        assert max(map(abs, es), default=0.0) <= pushed + profile.material.retract_mm + 1e-4
    # what E measures is unchanged: filament = the roads' volume, E per mm exact
    assert g.filament_mm == pytest.approx(res.stats.filament_mm, rel=1e-6)


def test_e_read_back_through_the_resets(profile, code_plate):
    """The vectorised reader and the test parser follow G92 E0 alike."""
    _, _, _, res, g = code_plate
    roads = read_roads(res.text)
    assert len(roads) == len(g.segments)
    assert roads.e.sum() == pytest.approx(g.filament_mm, rel=1e-9)
    assert (roads.e > 0).all()


# ---------------------------------------------------------------- seams

def test_cylinder_seams_line_up_at_the_rear(profile):
    layers = cylinder_layers(profile, 8.0, 1.5, centre=(3.0, -2.0))
    _, res, g = gcode_of(layers, profile)
    loops = outer_loops(g)
    seams = np.array([v[0][0] for k, v in sorted(loops.items())])
    assert len(seams) == len(layers)
    assert np.ptp(seams, axis=0).max() < 0.01               # one place, every layer
    dx, dy = res.placement.dx, res.placement.dy
    # the rear of the outer wall: y = centre + r - w / 2
    assert seams[0] == pytest.approx((3.0 + dx, -2.0 + 8.0 - 0.2 + dy), abs=0.01)


def test_seams_aligned_and_away_from_the_code(profile):
    """A box whose rear middle is the 'code': the seams go round it, and
    stay in one place."""
    layers = box_layers(profile, (20.0, 12.0), 1.5)
    square = box(4.0, 6.0, 16.0, 14.0)
    plan, res, g = gcode_of(layers, profile, avoid=square)
    dx, dy = res.placement.dx, res.placement.dy
    seams = np.array([v[0][0] for _, v in sorted(outer_loops(g).items())]) - (dx, dy)
    assert np.ptp(seams, axis=0).max() < 0.01
    assert not shapely.intersects_xy(square, seams[:, 0], seams[:, 1]).any()
    # without the square: the middle of the rear edge
    _, res2, g2 = gcode_of(layers, profile)
    s2 = np.array([v[0][0] for _, v in sorted(outer_loops(g2).items())]) - (dx, dy)
    assert s2[0] == pytest.approx((10.0, 12.0 - 0.2), abs=0.01)


def test_seams_stay_aligned_on_changing_outlines(blob):
    """Outlines that move from layer to layer: the seam moves with the rear
    of the outline, never jumps round it."""
    layers, (_, res, g) = blob
    loops = outer_loops(g)
    main = [max(v, key=lambda lp: len(lp[1]))[0] for _, v in sorted(loops.items())]
    jumps = np.hypot(*np.diff(np.array(main), axis=0).T)
    assert np.median(jumps) < 0.5 and jumps.max() < 3.0, jumps.round(2)


def test_code_plate_seams_outside_the_square(code_plate):
    """Every outer loop that leaves the code's square has its seam outside
    it; the loops inside (round the grooves) keep theirs in one place."""
    layers, square, _, res, g = code_plate
    dx, dy = res.placement.dx, res.placement.dy
    sq = shapely.affinity.translate(square, dx, dy)
    loops = outer_loops(g)
    n = 0
    for layer, lps in loops.items():
        for seam, pts in lps:
            if not sq.contains(LineString(pts)):
                n += 1
                assert sq.exterior.distance(shapely.Point(seam)) > 0.1 or \
                    not sq.contains(shapely.Point(seam)), (layer, seam)
    assert n >= len(loops)
    # groove loops: each seam within a road width of one of the layer below
    grooved = sorted(k for k, v in loops.items() if len(v) > 5)
    assert len(grooved) >= 3
    for a, b in zip(grooved, grooved[1:]):
        below = np.array([s for s, _ in loops[a]])
        for s, _ in loops[b]:
            assert np.hypot(*(below - s).T).min() <= 0.4 + 1e-3, (b, s)


# ---------------------------------------------------------------- travel

def test_travel_round_a_groove_is_combed():
    region = box(0, 0, 10, 10).difference(box(3, 3, 7, 7))
    comb = region.buffer(-0.2, join_style="mitre")
    roads = [Road(np.array([[1.0, 5.0], [2.0, 5.0]]), 0.4, 0.14, Feature.WALL_INNER, 20.0),
             Road(np.array([[8.0, 5.0], [9.0, 5.0]]), 0.4, 0.14, Feature.WALL_INNER, 20.0)]
    moves = paths.with_travels(roads, region, (1.0, 5.0), retract_min=1.5, z_hop=0.3,
                               comb=[comb, region])
    t = [m for m in moves if isinstance(m, Travel)][0]
    assert not t.retract and t.hop == 0.0 and t.via is not None and len(t.via) >= 2
    path = LineString(t.points)
    assert region.buffer(1e-3).contains(path)
    assert t.length <= paths.COMB_RATIO * 6.0 + paths.COMB_EXTRA
    # across air it still retracts
    two = box(0, 0, 4, 4).union(box(10, 0, 14, 4))
    roads = [Road(np.array([[1.0, 2.0], [2.0, 2.0]]), 0.4, 0.14, Feature.WALL_INNER, 20.0),
             Road(np.array([[11.0, 2.0], [12.0, 2.0]]), 0.4, 0.14, Feature.WALL_INNER, 20.0)]
    moves = paths.with_travels(roads, two, (1.0, 2.0), retract_min=1.5, z_hop=0.3,
                               comb=[two.buffer(-0.2), two])
    t = [m for m in moves if isinstance(m, Travel)][0]
    assert t.retract and t.via is None


def test_retractions_only_where_travel_leaves_the_part(profile, code_plate):
    """In the G-code: a retracted travel's straight line leaves the layer's
    region; an unretracted one longer than retract_min_travel_mm (combed)
    stays in it."""
    layers, _, plan, res, g = code_plate
    dx, dy = res.placement.dx, res.placement.dy
    regions = {lt.number: lt.region.buffer(2e-3) for lt in plan.part_layers}
    for r in regions.values():
        shapely.prepare(r)
    # one travel = the run of G0 moves between two extrusions
    events = sorted([(t.line, "t", t) for t in g.travels if t.layer is not None and t.layer >= 0]
                    + [(s.line, "s", s) for s in g.segments])
    runs, cur = [], []
    for _, kind, m in events:
        if kind == "t" and m.z0 == m.z1:
            cur.append(m)
        elif kind == "s":
            if cur:
                runs.append(cur)
            cur = []
    retracted = combed = 0
    for run in runs:
        layer = run[0].layer
        if layer not in regions or any(t.layer != layer for t in run):
            continue
        pts = [(run[0].x0 - dx, run[0].y0 - dy)] + [(t.x1 - dx, t.y1 - dy) for t in run]
        if any(np.isnan(p).any() for p in pts):
            continue
        straight = LineString([pts[0], pts[-1]])
        if run[0].retracted or run[-1].retracted:
            retracted += 1
            assert not regions[layer].contains(straight), (layer, run[0].line)
        elif straight.length > profile.process.retract_min_travel_mm:
            assert regions[layer].contains(LineString(pts)), (layer, run[0].line)
            combed += len(pts) > 2
    assert combed > 20
    grooved = [lt for lt in plan.part_layers if len(lt.region.geoms[0].interiors) > 5]
    crossing = sum(1 for lt in grooved for t in lt.travels
                   if t.length > profile.process.retract_min_travel_mm and
                   not lt.region.buffer(1e-3).contains(LineString([t.start, t.end])))
    # most travels that would cross a groove go round it instead
    assert retracted < 0.5 * crossing, (retracted, crossing)
