"""printer/safety.py: every command checked against the machine's limits
before the first byte goes out (issue 14).  Today nothing checks a job:
`printf 'M104 S400\\nM140 S200\\nG1 X500 Z300\\n' | qr3d stream` sends it all."""

import math
import random
import subprocess
import sys
from types import SimpleNamespace

import pytest

from printer.errors import JobError
from printer.gcode import parse_job
from printer.safety import EDGE_TOL, MachineLimits, check_job, limits_of

LIM = MachineLimits(max_nozzle_c=300, max_bed_c=110, x=(0.0, 200.0), y=(0.0, 200.0), z=(0.0, 180.0))
HOME = "G28\n"


def check(text: str, limits=LIM, **kw) -> None:
    check_job(parse_job(text.split("\n")), limits, source="h.gcode", **kw)


def refused(text: str, limits=LIM, **kw) -> str:
    with pytest.raises(JobError) as ei:
        check(text, limits, **kw)
    return str(ei.value)


def test_the_issue_example():
    assert refused("M104 S400\nM140 S200\nG1 X500 Z300") == (
        "h.gcode: line 1 (file line 1): M104 S400: nozzle target 400 °C is above the "
        "printer's maximum 300 °C (printer.max_nozzle_c)")
    assert refused("M140 S200\nG1 X500 Z300") == (
        "h.gcode: line 1 (file line 1): M140 S200: bed target 200 °C is above the "
        "printer's maximum 110 °C (printer.max_bed_c)")
    assert refused("G1 X500 Z300") == (
        "h.gcode: line 1 (file line 1): G1 X500 Z300: the move ends at X 500 mm, outside the "
        "build volume X 0 .. 200 mm (printer.bed_x_mm)")


def test_line_numbers_count_command_lines_and_give_the_file_line():
    msg = refused(";FLAVOR:Marlin\n\nG28 ; home\n   \n;LAYER:0\nG1 X10\nG1 X500 Y10")
    assert msg.startswith("h.gcode: line 3 (file line 7): G1 X500 Y10: ")


# ---------------------------------------------------------------- temperatures

@pytest.mark.parametrize("cmd, what", [
    ("M104 S301", "nozzle target 301 °C is above"), ("M109 S301", "nozzle target 301"),
    ("M109 R300.5", "nozzle target 300.5 °C is above"), ("M104 S200 B310", "nozzle target 310"),
    ("M140 S111", "bed target 111 °C is above"), ("M190 S111", "bed target 111"),
    ("M190 R120", "bed target 120"),
    ("M104 S-1", "nozzle target -1 °C is negative"), ("M140 S-0.5", "bed target -0.5 °C is negative"),
    ("M109 R-5", "negative"),
    ("M303 S310", "nozzle target 310"), ("M303 E0 S310 C8", "nozzle target 310"),
    ("M303 E-1 S120", "bed target 120"),
    ("M145 S0 H310 B60", "nozzle target 310"), ("M145 S1 H200 B120", "bed target 120"),
    ("m104 s400", "nozzle target 400"), ("M104 S 400", "nozzle target 400"),
])
def test_heater_targets_above_the_maximum_or_negative_are_refused(cmd, what):
    assert what in refused(cmd)
    assert what in refused(f"{HOME}G1 X10 Y10 Z10\n{cmd}\nG1 X20")


@pytest.mark.parametrize("cmd", ["M104 S300", "M109 S300", "M109 R300", "M140 S110", "M190 R110",
                                 "M104 S0", "M104", "M104 T0 S250", "M106 S255", "M303 E-1 S100",
                                 "M149 F", "M117 M104 S400", "M118 S999"])
def test_targets_within_the_limits_pass(cmd):
    check(cmd)


def test_g26_checks_its_temperatures():
    assert "nozzle target 310" in refused(HOME + "G26 H310")
    assert "bed target 115" in refused(HOME + "G26 B115")


# ---------------------------------------------------------------- the build volume

@pytest.mark.parametrize("axis, key, hi", [("X", "printer.bed_x_mm", 200), ("Y", "printer.bed_y_mm", 200),
                                           ("Z", "printer.height_mm", 180)])
def test_every_end_point_is_inside_the_build_volume(axis, key, hi):
    check(f"{HOME}G1 {axis}{hi}\nG1 {axis}0")
    check(f"{HOME}G1 {axis}{hi + EDGE_TOL * 0.9:.7f}\nG1 {axis}{-EDGE_TOL * 0.9:.7f}")
    msg = refused(f"{HOME}G1 {axis}{hi + 2 * EDGE_TOL:.7f}")
    assert msg.endswith(f"the move ends at {axis} {hi}.000002 mm, outside the build volume "
                        f"{axis} 0 .. {hi} mm ({key})")
    assert f"{axis} -0.000002 mm" in refused(f"{HOME}G1 {axis}-0.000002")
    assert f"{axis} -1 mm" in refused(f"{HOME}G0 {axis}-1")


def test_relative_moves_add_up():
    check(HOME + "G1 X100\nG91\n" + "G1 X1\n" * 100)
    msg = refused(HOME + "G1 X100\nG91\n" + "G1 X1 E0.1\n" * 101)
    assert msg.startswith("h.gcode: line 104 (file line 104): G1 X1 E0.1: the move ends at X 201 mm")
    check(HOME + "G91\nG1 Z10\nG90\nG1 Z5")          # back to absolute


def test_the_profiles_end_gcode_lifts_z_by_10_from_where_the_print_ended():
    end = "G91\nG1 E-2 F2160\nG1 Z10 F1500\nG90\nG28 X0 Y0\nM84"
    check(f"{HOME}G1 Z170\n{end}")
    assert "Z 180.5 mm" in refused(f"{HOME}G1 Z170.5\n{end}")


def test_g92_offsets_the_coordinates_that_follow():
    check(HOME + "G1 X150\nG92 X0\nG1 X50")
    msg = refused(HOME + "G1 X150\nG92 X0\nG1 X51")
    assert "X 201 mm (machine coordinates), outside" in msg
    # G28 homes and clears the offset of the axes it names only
    check(HOME + "G1 X150 Y150\nG92 X0 Y0\nG28 X\nG1 X200 Y50")
    assert "Y 201 mm" in refused(HOME + "G1 X150 Y150\nG92 X0 Y0\nG28 X\nG1 X200 Y51")


def test_e_is_not_a_bounded_axis():
    check(HOME + "M82\nG1 E100000\nG92 E-5000\nM83\nG1 E-99999\nG91\nG1 E123456")


# ---------------------------------------------------------------- an unknown position

def test_before_homing_absolute_coordinates_are_checked_and_relative_ones_refused():
    check("G1 X10 Y10 Z10")
    check("G1 Z5")                                    # only Z moves: X and Y stay where they are
    assert "X 500 mm" in refused("G1 Z5\nG1 X500")
    msg = refused("G91\nG1 Z5")
    assert msg == ("h.gcode: line 2 (file line 2): G1 Z5: a relative move (G91) of Z from an unknown "
                   "position cannot be checked: home the axis (G28) or set its position (G92) first")
    check("G1 Z5\nG91\nG1 Z5")                        # Z became known
    assert "of X from an unknown position" in refused("G1 Z5\nG91\nG1 Z5\nG1 X1")
    assert "unknown X/Y position" in refused("G2 X10 Y10 I5 J5")


def test_homing_some_axes_leaves_the_others_unknown():
    check("G28 X\nG91\nG1 X10")
    assert "of Y from an unknown position" in refused("G28 X0\nG91\nG1 Y10")
    check("G28 W\nG91\nG1 X1 Y1 Z1")                # no X Y Z named: all axes


def test_g92_on_an_unknown_axis_says_where_the_head_is():
    check("G92 X10 Y10 Z10\nG91\nG1 X-10 Y190 Z170")
    assert "G92 sets the position to X 500 mm, outside" in refused("G92 X500")
    assert "Z 181 mm" in refused("G92 Z10\nG91\nG1 Z171")


@pytest.mark.parametrize("cmd", ["G29", "G29 P1", "G12", "G27", "G30", "G34", "G61", "M48", "M84",
                                 "M18"])
def test_firmware_moves_make_the_position_unknown(cmd):
    assert "from an unknown position" in refused(f"{HOME}{cmd}\nG91\nG1 Z1")
    check(f"{HOME}{cmd}\nG1 Z5\nG91\nG1 Z1")


def test_m84_with_a_timeout_moves_nothing():
    check(HOME + "M84 S60\nG91\nG1 Z1")


def test_start_judges_only_the_lines_sent_but_follows_the_state_before():
    text = "M104 S400\nG28\nG1 X500\nG91\nG1 X10\nG1 X10"
    assert "line 1 " in refused(text)
    assert "line 3 " in refused(text, start=2)
    assert "X 510 mm" in refused(text, start=4)      # X 500 is not judged, but it is where X is
    check(HOME + "G1 X100\nG91\nG1 X50\nG1 X50", start=4)
    assert "X 210 mm" in refused(HOME + "G1 X100\nG91\nG1 X60\nG1 X50", start=4)
    assert "unknown position" in refused("G91\nG1 X1\nG1 X1", start=3)
    check("G1 X1", start=5)                          # nothing left to send


# ---------------------------------------------------------------- read as Marlin reads

@pytest.mark.parametrize("text", [
    "g1 x500", "G1 X 500", "G1X500", "G01 X500", "G 1 X500", "G1.5 X500", "G0 F7200 X500 Y10",
    "G1 X10\nX500", "G1 X10\nF1200 X500", "G1 Y10 Z10 X500",
])
def test_moves_are_read_as_marlin_reads_them(text):
    assert "X 500 mm" in refused(HOME + text)


@pytest.mark.parametrize("text", ["M117 X500 Z900", "M118 G1 X500", "M0 X500", "G4 S500", "G1 X",
                                  "G1 X10E500", "G1 X1e3", "T0", "M107", "G21\nG1 X1"])
def test_what_is_not_a_move_out_of_the_volume(text):
    check(HOME + text)


@pytest.mark.parametrize("text", ["G1 X1 X2", "G1 X1 x2", "G0 Y1 Z2 Y3", "G2 X1 I1 I2", "G92 X1 X2"])
def test_an_axis_given_twice_is_refused(text):
    assert "is given twice: Marlin builds differ on which one counts" in refused(HOME + "G1 X10 Y10\n"
                                                                                + text)


@pytest.mark.parametrize("cmd, phrase", [
    ("G20", "INCH_MODE_SUPPORT"), ("G18", "CNC_WORKSPACE_PLANES"), ("G19", "CNC_WORKSPACE_PLANES"),
    ("G5 I1 J1 P1 Q1 X10 Y10", "Bezier"), ("G6 X1", "G6"), ("G38.2 Z-10", "probing"),
    ("G54", "workspace"), ("G53 G1 X10", "workspace"), ("G92.1", "G92 subcode"),
    ("G92.9 X0", "G92 subcode"), ("M92 X1000", "steps per mm"), ("M206 Z-5", "home offsets"),
    ("M428", "home offsets"), ("M211 S0", "software endstops"), ("M302 P1", "cold extrusion"),
    ("M302 S0", "cold extrusion"), ("M290 Z-5", "babystepping"), ("M906 X2000", "motor currents"),
    ("M907 X1500", "motor currents"),
])
def test_commands_the_check_cannot_follow_are_refused(cmd, phrase):
    msg = refused(f"{HOME}G1 X10\n{cmd}\nG1 X20")
    assert msg.startswith(f"h.gcode: line 3 (file line 3): {cmd}: ") and phrase in msg


@pytest.mark.parametrize("cmd", ["G21", "G17", "G90", "M211 S1", "M211", "M302", "M82", "M83",
                                 "G92 E0", "M149 C", "M600"])
def test_harmless_relatives_of_refused_commands_pass(cmd):
    check(f"{HOME}{cmd}\nG1 X10")


def test_the_first_problem_in_the_file_is_the_one_named():
    assert "line 2 " in refused(HOME + "G1 X500\nM104 S400")
    assert "line 2 " in refused(HOME + "M104 S400\nG1 X500")
    assert "line 3 " in refused(HOME + "G1 X10\nM92 X1\nG1 X500")
    assert "line 2 " in refused(HOME + "G1 X1 X2\nM104 S400")


# ---------------------------------------------------------------- arcs

def test_arcs_are_bounded_by_their_extent():
    start = HOME + "G1 X10 Y100\n"
    check(start + "G2 X190 Y100 I90 J0")                  # clockwise over the top: y up to 190
    check(start + "G3 X190 Y100 I90 J0")                  # counter-clockwise under: y down to 10
    check(start + "G3 X10 Y100 I90 J0")                   # a full circle of radius 90
    assert "the arc reaches Y -43.588989 mm" in refused(start + "G3 X190 Y100 R-100")  # the long way
    check(start + "G3 X190 Y100 R100")                    # the short way
    check(HOME + "G1 X0 Y100\nG2 I100")                  # a full circle touching all four edges
    assert "the arc reaches X 400 mm" in refused(HOME + "G1 X100 Y100\nG2 I150")
    # an arc whose circle leaves the volume while the arc itself does not
    # centre (8, 15), radius 10: from the bottom to the right, a quarter counter-clockwise
    check(HOME + "G1 X8 Y5\nG3 X18 Y15 I0 J10")
    assert "the arc reaches X -2 mm" in refused(HOME + "G1 X8 Y5\nG3 X18 Y15 I0 J10 P1")  # a circle first
    assert "the arc reaches X -2 mm" in refused(HOME + "G1 X8 Y5\nG2 X18 Y15 I0 J10")     # the long way
    assert "the arc ends at Z 181 mm" in refused(HOME + "G1 X10 Y10 Z170\nG3 X20 Y20 I10 J0 Z181")


def test_arcs_marlin_would_not_draw_are_refused():
    assert "needs I/J" in refused(HOME + "G1 X10 Y10\nG2 X20 Y20")
    assert "needs I/J" in refused(HOME + "G1 X10 Y10\nG2 X20 Y20 I0 J0")
    assert "R != 0" in refused(HOME + "G1 X10 Y10\nG2 X20 Y20 R0")
    assert "R != 0" in refused(HOME + "G1 X10 Y10\nG2 X10 Y10 R5")


def test_relative_arcs():
    check(HOME + "G1 X100 Y100\nG91\nG2 X20 Y0 I10 J0\nG1 X80")
    assert "X 201 mm" in refused(HOME + "G1 X100 Y100\nG91\nG2 X20 Y0 I10 J0\nG1 X81")


def marlin_arc_path(start, target, offset, clockwise, circles=0, step=1e-3):
    """Points of the path Marlin 2.1's plan_arc (G2_G3.cpp) drives, densely."""
    rax, ray = -offset[0], -offset[1]
    radius = math.hypot(rax, ray)
    cx, cy = start[0] - rax, start[1] - ray
    rtx, rty = target[0] - cx, target[1] - cy
    travel = math.atan2(rax * rty - ray * rtx, rax * rtx + ray * rty)
    if travel < 0:
        travel += 2 * math.pi
    if clockwise:
        travel -= 2 * math.pi
    if abs(travel) < 1e-6 and math.dist(start, target) < 1e-6:
        travel = 2 * math.pi
    total = travel + (2 * math.pi if travel >= 0 else -2 * math.pi) * circles
    a0 = math.atan2(ray, rax)
    k = max(1, int(abs(total) / step))
    pts = [(cx + radius * math.cos(a0 + total * i / k), cy + radius * math.sin(a0 + total * i / k))
           for i in range(k)]
    return pts + [tuple(target)]


def marlin_r_offset(start, target, r, clockwise):
    """G2_G3.cpp: the centre of an R-form arc, relative to the start."""
    dx, dy = (target[0] - start[0]) / 2, (target[1] - start[1]) / 2
    e = -1 if clockwise ^ (r < 0) else 1
    length = math.hypot(dx, dy)
    h2 = (r - length) * (r + length)
    h = math.sqrt(h2) if h2 >= 0 else 0.0
    return dx - dy / length * e * h, dy + dx / length * e * h


def judge_arc(pts, box, text: str, seen: dict) -> None:
    """The check accepts the arc exactly when Marlin's path of it (pts) stays
    inside the box; arcs within 1 um of an edge are not judged."""
    lo = [min(p[a] for p in pts) for a in (0, 1)]
    hi = [max(p[a] for p in pts) for a in (0, 1)]
    inside = all(lo[a] > box[a][0] + 1e-3 and hi[a] < box[a][1] - 1e-3 for a in (0, 1))
    outside = any(lo[a] < box[a][0] - 1e-3 or hi[a] > box[a][1] + 1e-3 for a in (0, 1))
    if not (inside or outside):
        return
    try:
        check(text)
        got = True
    except JobError:
        got = False
    assert got == inside, text
    seen[inside] += 1


def test_r_form_arc_extent_matches_marlins_path():
    rnd = random.Random(41)
    box = LIM.box()
    seen = {True: 0, False: 0}
    for _ in range(300):
        sx, sy, tx, ty = (float(f"{rnd.uniform(20, 180):.4f}") for _ in range(4))
        r = float(f"{rnd.choice([-1, 1]) * rnd.uniform(0.3, 1.5) * math.dist((sx, sy), (tx, ty)) / 2:.4f}")
        cw = rnd.random() < 0.5
        pts = marlin_arc_path((sx, sy), (tx, ty), marlin_r_offset((sx, sy), (tx, ty), r, cw), cw)
        text = f"{HOME}G1 X{sx} Y{sy}\nG{2 if cw else 3} X{tx} Y{ty} R{r}"
        judge_arc(pts, box, text, seen)
    assert seen[True] > 30 and seen[False] > 30


def test_arc_extent_matches_marlins_path():
    rnd = random.Random(14)
    box = LIM.box()
    seen = {True: 0, False: 0}
    for _ in range(400):
        sx, sy = rnd.uniform(20, 180), rnd.uniform(20, 180)
        i, j = rnd.uniform(-60, 60), rnd.uniform(-60, 60)
        r = math.hypot(i, j)
        cx, cy = sx + i, sy + j
        phi = rnd.uniform(0, 2 * math.pi)
        tx, ty = cx + r * math.cos(phi), cy + r * math.sin(phi)
        if rnd.random() < 0.2:                         # off the circle: Marlin's last segment
            tx, ty = tx + rnd.uniform(-3, 3), ty + rnd.uniform(-3, 3)
        cw = rnd.random() < 0.5
        circles = 1 if rnd.random() < 0.1 else 0
        sx, sy, tx, ty, i, j = (float(f"{v:.4f}") for v in (sx, sy, tx, ty, i, j))  # as written
        pts = marlin_arc_path((sx, sy), (tx, ty), (i, j), cw, circles)
        text = (f"{HOME}G1 X{sx:.4f} Y{sy:.4f}\nG{2 if cw else 3} X{tx:.4f} Y{ty:.4f} "
                f"I{i:.4f} J{j:.4f}" + (" P1" if circles else ""))
        judge_arc(pts, box, text, seen)
    assert seen[True] > 50 and seen[False] > 50


# ---------------------------------------------------------------- limits and the real thing

def test_limits_of_reads_printer_settings_by_name():
    ns = SimpleNamespace(max_nozzle_c=285, max_bed_c=110, bed_x_mm=200.0, bed_y_mm=190.0,
                         height_mm=180.0, other=1)
    assert limits_of(ns) == MachineLimits(285.0, 110.0, (0.0, 200.0), (0.0, 190.0), (0.0, 180.0))
    from qr3d_slice.profile import load_profile
    profile = load_profile("zortrax-m200-abs")
    assert limits_of(profile.printer) == limits_of(profile) == MachineLimits(
        285.0, 110.0, (0.0, 200.0), (0.0, 200.0), (0.0, 180.0))


def test_printer_does_not_import_qr3d_slice():
    code = ("import sys, printer.safety; "
            "print(sorted(m for m in sys.modules if m.startswith('qr3d_slice')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("kw", [dict(x=(10.0, 5.0)), dict(z=(0.0, math.nan)), dict(max_nozzle_c=-1),
                                dict(max_bed_c=math.inf)])
def test_machine_limits_must_make_sense(kw):
    args = dict(max_nozzle_c=300, max_bed_c=110, x=(0.0, 200.0), y=(0.0, 200.0), z=(0.0, 180.0))
    with pytest.raises(ValueError):
        MachineLimits(**{**args, **kw})


def test_the_slicers_gcode_passes_and_a_smaller_printer_refuses_it():
    from qr3d_slice.gcode import write_gcode
    from qr3d_slice.profile import load_profile
    from qr3d_slice.slicer.toolpaths import build_toolpaths
    from support.synthetic_parts import box_layers

    profile = load_profile("zortrax-m200-abs")
    res = write_gcode(build_toolpaths(box_layers(profile, (20.0, 12.0), 1.0), profile), profile,
                      name="box")
    job = parse_job(res.text.splitlines())
    check_job(job, limits_of(profile), source="box.gcode")
    small = MachineLimits(285, 110, (0.0, 105.0), (0.0, 200.0), (0.0, 180.0))
    with pytest.raises(JobError, match=r"box.gcode: line \d+ \(file line \d+\): G[01] .*X 10[5-9]"):
        check_job(job, small, source="box.gcode")
    cold = MachineLimits(250, 110, (0.0, 200.0), (0.0, 200.0), (0.0, 180.0))
    with pytest.raises(JobError, match="M104 S275: nozzle target 275 °C is above the printer's "
                                       r"maximum 250 °C \(printer.max_nozzle_c\)"):
        check_job(job, cold, source="box.gcode")
