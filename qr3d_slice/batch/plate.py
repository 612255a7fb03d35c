"""Plates: as many parts as fit on the printer's bed in one G-code, each
with its own code (``qr3d batch --plate``).

A part's footprint is everything its plan puts on the bed -- raft, skirt,
roads and travels -- so parts set ``spacing`` apart never touch.  The slots
are a grid of footprints ``spacing`` apart, centred on the bed, filled row
by row from the front left (Y up, X right).  A plate's G-code prints layer
by layer: every part's layer at that height, one part after another, with a
retracted travel between them (they cross air).  Layers of equal height
(to 1e-6 mm) print together; a code whose grooves left its top a layer
higher or lower just has that layer alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import QR3DError
from ..slicer.layer import LayerToolpaths, PrintPlan, Road, Travel

Z_EQUAL = 1e-6      # mm: layers of the parts at these heights print together


@dataclass(frozen=True)
class Slot:
    index: int            # 0-based place on the plate
    dx: float             # machine XY = part XY + (dx, dy)
    dy: float


def footprint(plan: PrintPlan) -> tuple[float, float, float, float]:
    """x0, y0, x1, y1 of every road and travel of the plan (part frame)."""
    pts = np.concatenate([m.points for lt in plan.layers for m in lt.moves])
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    return float(x0), float(y0), float(x1), float(y1)


def least_extent(part) -> tuple[float, float]:
    """A lower bound of the width and depth of any plan of ``part``, from its
    shape alone: its outline's extent (surfaces sampled on a grid, or the
    B-rep's tight box) less one road width (the outer wall's centre lies
    half a road inside the outline on each side).  A code's grooves cut in,
    never out, so every code's footprint is at least this wide: a batch can
    refuse a part too big for the bed before it embeds a single code."""
    if part.is_step:
        from ..brep import bounds
        lo, hi = bounds(part.solid.brep)
        x0, y0, x1, y1 = lo[0], lo[1], hi[0], hi[1]
    else:
        pts = []
        for patches in part.solid_spec().surfaces:
            for surf in patches:
                (u0, u1), (v0, v1) = surf.domain
                pts.append(surf.grid(np.linspace(u0, u1, 33), np.linspace(v0, v1, 33))
                           .reshape(-1, 3)[:, :2])
        pts = np.concatenate(pts)
        (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    w = part.profile.process.road_width_mm
    return float(max(0.0, x1 - x0 - w)), float(max(0.0, y1 - y0 - w))


def check_room(part) -> None:
    """Refuse, before any work, a part that cannot fit the bed even alone
    (slots() says so exactly once the first code's plan exists)."""
    pr = part.profile.printer
    w, h = least_extent(part)
    for size, bed, key in ((w, pr.bed_x_mm, "printer.bed_x_mm"), (h, pr.bed_y_mm, "printer.bed_y_mm")):
        if size > bed:
            raise QR3DError(None, key, f"the part is at least {w:.1f} x {h:.1f} mm: no room for "
                            f"it on the {pr.bed_x_mm:g} x {pr.bed_y_mm:g} mm bed")


def slots(foot, bed_x: float, bed_y: float, spacing: float) -> list[Slot]:
    """The places of a plate, front row first, each row left to right."""
    x0, y0, x1, y1 = foot
    w, h = x1 - x0, y1 - y0
    nx = math.floor((bed_x + spacing + 1e-9) / (w + spacing))
    ny = math.floor((bed_y + spacing + 1e-9) / (h + spacing))
    if nx < 1 or ny < 1:
        raise QR3DError(None, "printer.bed_x_mm" if nx < 1 else "printer.bed_y_mm",
                        f"the part with its raft and skirt takes {w:.1f} x {h:.1f} mm: no room "
                        f"for it on the {bed_x:g} x {bed_y:g} mm bed")
    sx = (bed_x - (nx * w + (nx - 1) * spacing)) / 2
    sy = (bed_y - (ny * h + (ny - 1) * spacing)) / 2
    return [Slot(j * nx + i, sx + i * (w + spacing) - x0, sy + j * (h + spacing) - y0)
            for j in range(ny) for i in range(nx)]


def _shifted(move, d: np.ndarray):
    if isinstance(move, Road):
        return Road(move.points + d, move.width, move.height, move.feature, move.speed,
                    move.closed, move.widths)
    return Travel(np.asarray(move.start) + d, np.asarray(move.end) + d, move.retract, move.hop,
                  None if move.via is None else np.asarray(move.via) + d)


def merge(plans: list[PrintPlan], places: list[Slot], *, z_hop: float = 0.0) -> PrintPlan:
    """One plan, in machine XY, that prints ``plans[i]`` at ``places[i]``."""
    if not plans or len(plans) != len(places):
        raise ValueError("one place per plan, at least one plan")
    layers: dict[float, list] = {}
    for plan, slot in zip(plans, places):
        d = np.array([slot.dx, slot.dy])
        for lt in plan.layers:
            key = round(lt.z / Z_EQUAL) * Z_EQUAL
            layers.setdefault(key, []).append((lt, d))
    out = []
    for number, key in _numbers(layers):
        group = layers[key]
        moves: list = []
        at = None
        for lt, d in group:
            mine = [_shifted(m, d) for m in lt.moves]
            if at is not None and mine:   # from the last part to this one: through air
                # (the plate's first part enters each layer as it would alone)
                first = mine[0]
                if isinstance(first, Travel):
                    mine[0] = Travel(at, first.end, True, max(first.hop, z_hop), first.via)
                else:
                    mine.insert(0, Travel(at, first.start, True, z_hop))
            moves += mine
            ends = [m.end for m in mine]
            at = np.asarray(ends[-1]) if ends else at
        lt0 = group[0][0]
        out.append(LayerToolpaths(number, lt0.z, lt0.height, tuple(moves)))
    pts = np.array([(b[0] + s.dx, b[1] + s.dy, b[3] + s.dx, b[4] + s.dy)
                    for b, s in ((p.part_bounds, s) for p, s in zip(plans, places))])
    b0 = plans[0].part_bounds
    bounds = (float(pts[:, 0].min()), float(pts[:, 1].min()), b0[2],
              float(pts[:, 2].max()), float(pts[:, 3].max()), max(p.part_bounds[5] for p in plans))
    return PrintPlan(tuple(out), bounds, plans[0].raft_height)


def _numbers(layers: dict) -> list[tuple[int, float]]:
    """;LAYER: numbers by height: the raft's (negative) as they were, the
    part's from 0 up."""
    keys = sorted(layers)
    raft = [k for k in keys if all(lt.number < 0 for lt, _ in layers[k])]
    part = [k for k in keys if k not in raft]
    return [(layers[k][0][0].number, k) for k in raft] + list(enumerate(part))


# ---------------------------------------------------------------- writing plates

@dataclass(frozen=True)
class PlateOptions:
    profile: object             # the batch's profile (bed size, z-hop, the G-code writer's)
    spacing: float = 5.0        # mm between two parts' footprints
    name: str = "part"


class PlateWriter:
    """Gathers the finished codes of a batch into plates and writes them.

    The rows to do are cut, in row order, into groups of as many as fit on
    the bed (from the first finished code's footprint); a group's plate is
    written once all its rows are back, with the codes that read (a code
    that does not read, or failed, is reported and keeps its slot empty).
    Plates are numbered on from the highest number the manifest already
    has, so a resumed batch never overwrites a plate it keeps."""

    def __init__(self, opts: PlateOptions, folder, rows: list[int], first_plate: int,
                 png: bool = False):
        self.o, self.folder, self.rows, self.png = opts, folder, list(rows), png
        self.first = first_plate
        self.per_plate: int | None = None
        self.seen: set[int] = set()
        self.waiting: dict[int, dict] = {}    # row -> result of a code that reads
        self.written: set[int] = set()

    def add(self, res: dict, readable: bool) -> list[tuple[int, list[dict]]]:
        """Take one row's result (a code that does not read is the caller's
        to report); the (group, codes) of every plate now complete."""
        self.seen.add(res["row"])
        if readable and res.get("plan_z") is not None:
            self.waiting[res["row"]] = res
            if self.per_plate is None:
                pr = self.o.profile.printer
                self.per_plate = len(slots(footprint(_plan(res)), pr.bed_x_mm, pr.bed_y_mm,
                                           self.o.spacing))
        if self.per_plate is None:
            return []
        k, out = self.per_plate, []
        for g in range(-(-len(self.rows) // k)):
            group = self.rows[g * k:(g + 1) * k]
            if g not in self.written and all(r in self.seen for r in group):
                self.written.add(g)
                codes = [self.waiting.pop(r) for r in group if r in self.waiting]
                if codes:
                    out.append((g, codes))
        return out

    def plate_number(self, g: int) -> int:
        return self.first + g

    def write(self, g: int, members: list[dict]) -> tuple[list[tuple], dict]:
        """(outputs, per-row plate fields) of group g: the plate's G-code
        (and picture) with its codes that read."""
        from ..gcode import Placement, write_gcode
        plans = [_plan(r) for r in members]
        feet = np.array([footprint(p) for p in plans])
        foot = (*feet[:, :2].min(axis=0), *feet[:, 2:].max(axis=0))
        pr, proc = self.o.profile.printer, self.o.profile.process
        places = slots(foot, pr.bed_x_mm, pr.bed_y_mm, self.o.spacing)
        if len(places) < len(members):
            raise QR3DError(None, "$", f"plate {self.plate_number(g)}: the codes' footprints "
                            f"differ so much that {len(members)} no longer fit ({len(places)} do)")
        places = places[:len(members)]
        merged = merge(plans, places, z_hop=proc.z_hop_mm)
        dz = members[0]["placement"][2]
        notes = [f"PLATE: {self.plate_number(g)}, {len(members)} parts, {self.o.spacing:g} mm apart"]
        fields = {}
        for r, s in zip(members, places):
            cx, cy = _centre(r.get("code_square"))
            notes.append(f"PLATE_PART: slot {s.index} row {r['row']} dx {s.dx:.3f} dy {s.dy:.3f} "
                         f"dz {dz:.3f} payload {r['payload']!r}")
            fields[r["row"]] = {"plate": self.plate_number(g), "slot": s.index,
                                "placement": [round(s.dx, 6), round(s.dy, 6), round(dz, 6)],
                                "x_mm": None if cx is None else round(cx + s.dx, 3),
                                "y_mm": None if cy is None else round(cy + s.dy, 3)}
        res = write_gcode(merged, self.o.profile, name=f"{self.o.name} plate {self.plate_number(g)}",
                          placement=Placement(0.0, 0.0, dz), notes=notes)
        from ..pipeline import check_printable
        check_printable(res.text, self.o.profile, source=f"plate {self.plate_number(g)}")
        name = f"plate-{self.plate_number(g):04d}.gcode"
        data = res.text.encode("utf-8")
        outputs = [(self.folder / name, data)]
        if self.png:
            outputs.append((self.folder / name.replace(".gcode", ".png"),
                            plate_picture(plans, feet, places, members, pr)))
        for f in fields.values():
            f["file"] = name
        return outputs, fields


def _plan(res: dict) -> PrintPlan:
    import pickle
    import zlib
    return pickle.loads(zlib.decompress(res["plan_z"]))


def _centre(square) -> tuple[float | None, float | None]:
    if not square:
        return None, None
    pts = np.asarray(square, dtype=float)[:-1]
    return float(pts[:, 0].mean()), float(pts[:, 1].mean())


def plate_picture(plans, feet, places, members, printer, px_per_mm: float = 4.0) -> bytes:
    """The bed from above: each part's first layer and its code's square,
    labelled with its row and payload (PNG)."""
    import cv2
    w, h = int(printer.bed_x_mm * px_per_mm), int(printer.bed_y_mm * px_per_mm)
    img = np.full((h, w, 3), 255, np.uint8)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (0, 0, 0), 1)      # the bed's edge

    def px(xy):
        xy = np.asarray(xy, dtype=float)
        return np.stack([xy[:, 0] * px_per_mm, h - 1 - xy[:, 1] * px_per_mm], axis=1).round().astype(np.int32)

    for plan, (x0, y0, _, _), s, r in zip(plans, feet, places, members):
        d = np.array([s.dx, s.dy])
        first = next((lt for lt in plan.layers if lt.number == 0), plan.layers[0])
        for road in first.roads:
            cv2.polylines(img, [px(road.points + d)], False, (150, 150, 150), 1)
        if r.get("code_square"):
            cv2.polylines(img, [px(np.asarray(r["code_square"]) + d)], True, (0, 0, 0), 2)
        label = f"{r['row']}: {r['payload']}"[:40]
        org = px([[x0 + s.dx + 1, y0 + s.dy + 1]])[0]
        cv2.putText(img, label, (int(org[0]), int(org[1])), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, (200, 0, 0), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes()
