"""G-code writer: a PrintPlan -> Marlin 2 G-code for the profile's printer.

The text follows Cura's conventions so common viewers and hosts read it:
a header (``;FLAVOR:Marlin``, ``;TIME:``, ``;Filament used:``, bounds,
``;LAYER_COUNT:``), ``;LAYER:n`` before each layer (raft layers negative,
the part from 0), ``;TYPE:WALL-OUTER|WALL-INNER|SKIN|FILL|SUPPORT|SKIRT``
before each run of one feature, ``;TIME_ELAPSED:`` after each layer.

Order at the start: M140 / M104 (start heating both), M190 / M109 (wait for
both), M107 (part fan off), the profile's start G-code, M82 + G92 E0.  No
E move comes before M109, so the firmware never sees an extrusion below
``material.min_extrude_c``.  The fan (``material.fan_percent``) comes on
from the part's second layer.

Extrusion is absolute (M82), reset by ``G92 E0`` at the start of every
layer, so E stays below one layer's filament (+ a retraction) and keeps
its 5 decimals' worth of precision in the firmware's float: a road of
width w, height h and length L pushes ``w * h * L / (pi d^2 / 4) *
material.flow`` mm of filament of diameter d.  Travels the planner marked
(``Travel.retract``: they cross air) are retracted (``material.retract_mm``
at ``retract_speed_mm_s``) and lifted by ``process.z_hop_mm``; a combed
travel passes its ``via`` points.

Cooling: a layer the estimate says takes less than
``material.min_layer_time_s`` is written again with its roads slowed by one
factor (never below ``material.min_print_speed_mm_s``), so a small layer
does not land on plastic still soft from the last.  Progress: with
``printer.progress_m73``, ``M73 P<percent> R<minutes left>`` after each
layer's ``G92 E0`` and ``M73 P100 R0`` at the end, for the printer's display.

Placement: the plan is in the part's XY and the stack's Z (part bottom at
0, raft below).  ``place`` centres the part's XY bounding box on the bed
and puts the part's bottom at the raft's top + gap (on the bed without a
raft); every coordinate is shifted by that (dx, dy, dz), written as
``;PLACEMENT: dx dy dz`` and returned.  Before a single line is produced the
writer checks that every move, raft and z-hop included, is inside the
build volume and that the temperatures are within the printer's limits;
otherwise it raises QR3DError and writes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from . import __version__
from .errors import QR3DError
from .gcode_estimate import move_times
from .slicer.layer import PrintPlan, Road, Travel

EDGE_TOL = 1e-6     # mm: a move exactly on the build volume's edge is inside
FAN_LAYER = 1       # part layer from which the part fan runs


@dataclass(frozen=True)
class Placement:
    """Part frame -> machine frame: machine = part + (dx, dy, dz)."""

    dx: float
    dy: float
    dz: float

    def comment(self) -> str:
        return f";PLACEMENT: {self.dx:.3f} {self.dy:.3f} {self.dz:.3f}"


@dataclass(frozen=True)
class GcodeStats:
    layer_count: int            # layers written, raft included
    raft_layers: int
    time_s: float               # estimated print time (motion only, no heating)
    filament_mm: float          # filament pushed (retractions excluded)
    filament_g: float
    bounds: tuple[float, float, float, float, float, float]  # extrusion min x y z, max x y z (machine)


@dataclass(frozen=True)
class GcodeResult:
    text: str | None            # the G-code, or None when it went to ``out``
    placement: Placement
    stats: GcodeStats


# ---------------------------------------------------------------- placement

def place(plan: PrintPlan, profile) -> Placement:
    """Centre the part's XY bounds on the bed; its bottom on the raft (or bed)."""
    x0, y0, z0, x1, y1, _ = plan.part_bounds
    pr = profile.printer
    return Placement(dx=float(pr.bed_x_mm / 2 - (x0 + x1) / 2),
                     dy=float(pr.bed_y_mm / 2 - (y0 + y1) / 2),
                     dz=float(plan.raft_height - z0))


def _plan_points(plan: PrintPlan) -> tuple[np.ndarray, np.ndarray]:
    """(all XY points of roads and travels, the top z of each layer incl. hop)."""
    xy, ztop = [], []
    for lt in plan.layers:
        hop = 0.0
        for m in lt.moves:
            if isinstance(m, Road):
                xy.append(m.points)
            else:
                xy.append(m.points)
                hop = max(hop, m.hop)
        ztop.append(lt.z + hop)
    return (np.concatenate(xy) if xy else np.zeros((0, 2))), np.asarray(ztop)


def check_plan(plan: PrintPlan, profile, placement: Placement) -> None:
    """Raise QR3DError unless every move is in the build volume and the
    temperatures are within the printer's limits."""
    pr, mat = profile.printer, profile.material
    if mat.nozzle_c > pr.max_nozzle_c:
        raise QR3DError(None, "material.nozzle_c",
                        f"{mat.nozzle_c} C is above the printer's maximum {pr.max_nozzle_c} C")
    if mat.bed_c > pr.max_bed_c:
        raise QR3DError(None, "material.bed_c",
                        f"{mat.bed_c} C is above the printer's maximum {pr.max_bed_c} C")
    if mat.nozzle_c < mat.min_extrude_c:
        raise QR3DError(None, "material.nozzle_c",
                        f"{mat.nozzle_c} C is below the minimum extrusion temperature "
                        f"{mat.min_extrude_c} C: the firmware would refuse to extrude")
    if not plan.layers:
        raise QR3DError(None, "$", "nothing to print: no layers")
    xy, ztop = _plan_points(plan)
    if len(xy) == 0:
        raise QR3DError(None, "$", "nothing to print: no roads")
    x = xy[:, 0] + placement.dx
    y = xy[:, 1] + placement.dy
    zb = min(lt.z - lt.height for lt in plan.layers) + placement.dz
    zt = float(ztop.max()) + placement.dz
    box = (float(x.min()), float(y.min()), zb, float(x.max()), float(y.max()), zt)
    limits = (pr.bed_x_mm, pr.bed_y_mm, pr.height_mm)
    names = ("printer.bed_x_mm", "printer.bed_y_mm", "printer.height_mm")
    for axis in range(3):
        lo, hi = box[axis], box[axis + 3]
        if lo < -EDGE_TOL or hi > limits[axis] + EDGE_TOL:
            raise QR3DError(None, names[axis],
                            f"the print spans {'XYZ'[axis]} {lo:.3f} .. {hi:.3f} mm, outside the "
                            f"build volume 0 .. {limits[axis]:g} mm (raft and z-hop included)")


# ---------------------------------------------------------------- writer

class _Emitter:
    """Lines of G-code plus the move table the time estimate runs on."""

    def __init__(self, profile, placement: Placement):
        self.p = profile
        self.pl = placement
        self.lines: list[str] = []
        self.pos = [math.nan, math.nan, math.nan]  # machine X Y Z (unknown after start G-code)
        self.e = 0.0              # E as written (reset by G92 E0 at each layer)
        self.e_base = 0.0         # filament pushed before the last reset (time estimate)
        self.filament = 0.0
        self.retracted = False
        self.feed = None
        self.rows: list[tuple[float, float, float, float, float]] = []  # target X Y Z E, feed mm/s
        self.printing: list[bool] = []   # per row: a road's move (slowed for cooling)
        self.slow = 1.0                  # road speed factor for the layer being written
        self.ext_min = np.full(3, np.inf)
        self.ext_max = np.full(3, -np.inf)
        d = profile.printer.filament_mm
        self.e_per_mm3 = profile.material.flow / (math.pi * d * d / 4)

    def mark(self) -> tuple:
        """The state before a layer, to write it again more slowly."""
        return (len(self.lines), len(self.rows), list(self.pos), self.e, self.e_base,
                self.filament, self.retracted, self.feed, self.ext_min.copy(), self.ext_max.copy())

    def rewind(self, mark: tuple) -> None:
        (n_lines, n_rows, pos, self.e, self.e_base, self.filament, self.retracted,
         self.feed, ext_min, ext_max) = mark
        self.pos, self.ext_min, self.ext_max = list(pos), ext_min.copy(), ext_max.copy()
        del self.lines[n_lines:], self.rows[n_rows:], self.printing[n_rows:]

    # -- primitives
    def _f(self, speed_mm_s: float) -> str:
        f = round(speed_mm_s * 60.0, 1)
        if f == self.feed:
            return ""
        self.feed = f
        return f" F{f:g}"

    def _row(self, feed):
        x, y, z = self.pos
        self.rows.append((x, y, z, self.e_base + self.e, feed))
        self.printing.append(False)

    def reset_e(self):
        """G92 E0: the next layer counts E from 0 (a retracted nozzle stays
        retracted: its unretraction pushes E to +retract_mm)."""
        self.lines.append("G92 E0")
        self.e_base += self.e
        self.e = 0.0

    def z_move(self, z: float):
        if self.pos[2] == z:
            return
        speed = self.p.printer.max_feedrate_z_mm_s
        self.lines.append(f"G0{self._f(speed)} Z{z:.3f}")
        self.pos[2] = z
        self._row(speed)

    def travel_xy(self, x: float, y: float):
        speed = self.p.process.travel_speed_mm_s
        self.lines.append(f"G0{self._f(speed)} X{x:.3f} Y{y:.3f}")
        self.pos[0], self.pos[1] = x, y
        self._row(speed)

    def retract(self):
        m = self.p.material
        if self.retracted or m.retract_mm <= 0:
            return
        self.e -= m.retract_mm
        self.lines.append(f"G1{self._f(m.retract_speed_mm_s)} E{self.e:.5f}")
        self._row(m.retract_speed_mm_s)
        self.retracted = True

    def unretract(self):
        m = self.p.material
        if not self.retracted:
            return
        self.e += m.retract_mm
        self.lines.append(f"G1{self._f(m.retract_speed_mm_s)} E{self.e:.5f}")
        self._row(m.retract_speed_mm_s)
        self.retracted = False

    def road(self, road: Road):
        self.unretract()
        seg = np.linalg.norm(np.diff(road.points, axis=0), axis=1)
        e = self.e + np.cumsum(seg * road.segment_widths) * (road.height * self.e_per_mm3)
        moved = seg > 1e-9                      # no G1 for a repeated point
        pts = road.points[1:][moved] + (self.pl.dx, self.pl.dy)
        e = e[moved]
        speed = road.speed * self.slow
        if self.slow < 1.0:   # cooling: never below the material's minimum (nor above the road's)
            speed = min(road.speed, max(speed, self.p.material.min_print_speed_mm_s))
        f = self._f(speed)
        z = self.pos[2]
        # Python floats: formatting numpy scalars one by one costs twice as much
        xs, ys, es = pts[:, 0].tolist(), pts[:, 1].tolist(), e.tolist()
        lines = [f"G1 X{x:.3f} Y{y:.3f} E{ei:.5f}" for x, y, ei in zip(xs, ys, es)]
        if f and lines:
            lines[0] = "G1" + f + lines[0][2:]
        self.lines.extend(lines)
        base = self.e_base
        self.rows.extend((x, y, z, base + ei, speed) for x, y, ei in zip(xs, ys, es))
        self.printing.extend([True] * len(e))
        if len(e):
            self.filament += e[-1] - self.e
            self.e = float(e[-1])
            self.pos[0], self.pos[1] = float(pts[-1, 0]), float(pts[-1, 1])
            allp = road.points + (self.pl.dx, self.pl.dy)
            self.ext_min = np.minimum(self.ext_min, [*allp.min(axis=0), z])
            self.ext_max = np.maximum(self.ext_max, [*allp.max(axis=0), z])


def _temperatures(profile) -> list[str]:
    m = profile.material
    return [f"M140 S{m.bed_c}", f"M104 S{m.nozzle_c}",
            f"M190 S{m.bed_c}", f"M109 S{m.nozzle_c}"]


def _gcode_block(text: str) -> list[str]:
    return [ln.rstrip() for ln in text.strip("\n").splitlines()]


def write_gcode(plan: PrintPlan, profile, *, name: str, out: TextIO | None = None,
                placement: Placement | None = None, notes=()) -> GcodeResult:
    """Marlin G-code for ``plan``; returned as text, or written to ``out``.

    ``placement`` defaults to ``place(plan, profile)``; ``notes``: more
    header comments (one line each, after ``;PLACEMENT:``).  Raises QR3DError
    (nothing written) when the print leaves the build volume or the
    profile's temperatures are out of the printer's range.
    """
    placement = placement or place(plan, profile)
    check_plan(plan, profile, placement)
    pr, mat = profile.printer, profile.material
    em = _Emitter(profile, placement)

    em.lines += _temperatures(profile)
    em.lines.append("M107")
    em.lines += _gcode_block(pr.start_gcode)
    em.lines += ["M82 ; absolute extrusion", "G92 E0"]

    layer_at: list[tuple[int, int, int]] = []   # (M73 line, ;TIME_ELAPSED line, rows before) per layer
    for lt in plan.layers:
        em.lines.append(f";LAYER:{lt.number}")
        rows_before = len(em.rows)
        em.reset_e()
        if pr.progress_m73:
            em.lines.append("")   # placeholder for M73: the progress needs the total time
        m73_at = len(em.lines) - 1 if pr.progress_m73 else -1
        if lt.number == FAN_LAYER and mat.fan_percent > 0:
            em.lines.append(f"M106 S{round(255 * mat.fan_percent / 100)}")
        _emit_cooled(em, lt, lt is plan.layers[-1])
        layer_at.append((m73_at, len(em.lines), rows_before))
        em.lines.append("")  # placeholder for ;TIME_ELAPSED:

    # time: the first move starts where it ends (the start G-code's position is unknown)
    cum = np.concatenate([[0.0], np.cumsum(_row_times(em, 0))])
    total = float(cum[-1])
    for i, (m73_at, elapsed_line, rows_before) in enumerate(layer_at):
        rows_after = layer_at[i + 1][2] if i + 1 < len(layer_at) else len(em.rows)
        em.lines[elapsed_line] = f";TIME_ELAPSED:{cum[rows_after]:.6f}"
        if m73_at >= 0:
            em.lines[m73_at] = _m73(cum[rows_before], total)
    if pr.progress_m73:
        em.lines.append(_m73(total, total))

    area = math.pi * pr.filament_mm ** 2 / 4
    filament_mm = float(em.filament)
    grams = filament_mm * area / 1000.0 * mat.density_g_cm3
    bounds = tuple(float(v) for v in (*em.ext_min, *em.ext_max))
    n_raft = sum(1 for lt in plan.layers if lt.number < 0)
    part_layers = [lt for lt in plan.layers if lt.number >= 0]
    layer_h = part_layers[1].height if len(part_layers) > 1 else part_layers[0].height
    stats = GcodeStats(layer_count=len(plan.layers), raft_layers=n_raft, time_s=total,
                       filament_mm=filament_mm, filament_g=grams, bounds=bounds)

    header = [
        ";FLAVOR:Marlin",
        f";TIME:{int(round(total))}",
        f";Filament used: {filament_mm / 1000.0:.5f}m",
        f";Filament mass: {grams:.3f}g",
        f";Layer height: {layer_h:g}",
        f";MINX:{bounds[0]:.3f}",
        f";MINY:{bounds[1]:.3f}",
        f";MINZ:{bounds[2]:.3f}",
        f";MAXX:{bounds[3]:.3f}",
        f";MAXY:{bounds[4]:.3f}",
        f";MAXZ:{bounds[5]:.3f}",
        f";TARGET_MACHINE.NAME:{pr.model}",
        f";Generated with qr3d {__version__}",
        f";NAME:{_one_line(name)}",
        f";PROFILE:{_one_line(profile.name)}",
        f";MATERIAL:{_one_line(mat.name)}",
        f";NOZZLE_TEMPERATURE:{mat.nozzle_c}",
        f";BED_TEMPERATURE:{mat.bed_c}",
        f";LAYER_COUNT:{len(plan.layers)}",
        f";RAFT_LAYERS:{n_raft}",
        placement.comment(),
        *(f";{_one_line(n)}" for n in notes),
    ]
    footer = [";End of Gcode", *_gcode_block(pr.end_gcode)]
    text = "\n".join(header + em.lines + footer) + "\n"
    if out is not None:
        out.write(text)
        return GcodeResult(None, placement, stats)
    return GcodeResult(text, placement, stats)


def _emit_layer(em: _Emitter, lt, last: bool) -> None:
    """One layer's travels and roads (its ;LAYER: and G92 E0 are written)."""
    pl = em.pl
    z = lt.z + pl.dz
    kind = None
    first = True
    for m in lt.moves:
        if isinstance(m, Travel):
            if m.retract and not math.isnan(em.pos[0]):  # not before the first road
                em.retract()
            x, y = m.end[0] + pl.dx, m.end[1] + pl.dy
            pts = [(x, y)]
            if m.via is not None and len(m.via):
                pts = [(float(vx) + pl.dx, float(vy) + pl.dy) for vx, vy in m.via] + pts
            if first:
                _layer_change(em, z, *pts[0], m.hop)
                pts = pts[1:]
            if pts:
                if m.hop > 0:
                    em.z_move(z + m.hop)
                for px, py in pts:
                    em.travel_xy(px, py)
                em.z_move(z)
        else:
            if first:  # a layer that starts where the last one ended
                _layer_change(em, z, m.start[0] + pl.dx, m.start[1] + pl.dy, 0.0)
            t = m.feature.gcode_type
            if t != kind:
                em.lines.append(f";TYPE:{t}")
                kind = t
            em.road(m)
        first = False
    if last:
        em.retract()  # the end G-code starts from a retracted nozzle


def _emit_cooled(em: _Emitter, lt, last: bool) -> None:
    """Write a layer; if it would take less than ``material.min_layer_time_s``
    (a small layer lands on plastic still soft from the last one), write it
    again with its roads slowed, as Cura and PrusaSlicer do.  Travels keep
    their speed; no road goes below ``material.min_print_speed_mm_s``.  The
    slow-down is solved on the estimate's own times, twice, since the
    acceleration makes a road's time not quite inverse to its speed."""
    min_time = em.p.material.min_layer_time_s
    mark = em.mark()
    _emit_layer(em, lt, last)
    if min_time <= 0:
        return
    slow = 1.0
    for _ in range(3):
        t = _row_times(em, mark[1])
        printing = np.asarray(em.printing[mark[1]:], dtype=bool)
        t_print, t_total = float(t[printing].sum()), float(t.sum())
        if t_total >= min_time * 0.99 or t_print <= 0:
            return
        want = min_time - (t_total - t_print)
        slow *= t_print / want
        em.rewind(mark)
        em.slow = slow
        _emit_layer(em, lt, last)
        em.slow = 1.0


def _row_times(em: _Emitter, first_row: int) -> np.ndarray:
    """Estimated seconds of the moves from ``first_row`` on, the move before
    them (or, for the first move, its own end) as the start."""
    rows = np.asarray(em.rows[max(first_row - 1, 0):], dtype=float)
    if len(rows) == 0:
        return np.zeros(0)
    xyze = _fill_unknown(rows[:, :4])
    if first_row == 0:
        xyze = np.vstack([xyze[:1], xyze])
        feeds = rows[:, 4]
    else:
        feeds = rows[1:, 4]
    pr = em.p.printer
    return move_times(xyze, feeds, acceleration=pr.acceleration_mm_s2,
                      max_feedrates=(pr.max_feedrate_x_mm_s, pr.max_feedrate_y_mm_s,
                                     pr.max_feedrate_z_mm_s, pr.max_feedrate_e_mm_s))


def _m73(elapsed: float, total: float) -> str:
    """Marlin's progress for the display: percent done, minutes remaining."""
    pct = int(100 * elapsed / total) if total > 0 else 100
    return f"M73 P{min(pct, 100)} R{math.ceil(max(total - elapsed, 0.0) / 60)}"


def _layer_change(em: _Emitter, z: float, x: float, y: float, hop: float) -> None:
    """Go to layer height z and to (x, y): up first, down last."""
    zz = z + hop
    current = em.pos[2]
    if math.isnan(current) or zz < current:
        em.travel_xy(x, y)
        em.z_move(zz)
    else:
        em.z_move(zz)
        em.travel_xy(x, y)
    em.z_move(z)


def _fill_unknown(xyze: np.ndarray) -> np.ndarray:
    """Replace the unknown (NaN) coordinates before the first known ones by
    the first known value (no time is counted for the first positioning)."""
    out = xyze.copy()
    for c in range(out.shape[1]):
        col = out[:, c]
        bad = np.isnan(col)
        if bad.all():
            col[:] = 0.0
        elif bad.any():
            first = col[np.argmax(~bad)]
            col[bad] = first  # NaNs only precede the first move on that axis
    return out


def _one_line(s: str) -> str:
    return " ".join(str(s).split())
