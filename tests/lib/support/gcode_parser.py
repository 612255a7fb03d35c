"""A small Marlin G-code interpreter for tests: ``from support.gcode_parser import parse_gcode``.

It follows G0/G1 X Y Z E F, G90/G91, G92, M82/M83, the temperature codes
M104/M109/M140/M190, the fan M106/M107, and Cura's ``;LAYER:n`` /
``;TYPE:X`` comments; other commands are kept but have no effect.

``parse_gcode(text)`` returns a ``Program`` with every extruding move
(``Segment``: its layer, type, XY ends, z, length, E pushed, feed and the
temperatures at the time), every travel, every retraction / unretraction
and the header comments.  Temperatures: ``nozzle_reached`` is the lowest
temperature the nozzle is known to have: M109 sets it, an M104 below it
lowers it (cooling), an M104 above it does not raise it (no wait).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


@dataclass
class Segment:
    line: int
    layer: int | None
    type: str | None
    x0: float
    y0: float
    x1: float
    y1: float
    z: float
    length: float
    e: float                  # filament pushed during the move (mm)
    feed: float               # mm/min
    nozzle_reached: float
    nozzle_target: float
    bed_target: float
    fan: int                  # 0..255


@dataclass
class Move:
    """A non-extruding XY/Z move."""
    line: int
    layer: int | None
    x0: float
    y0: float
    z0: float
    x1: float
    y1: float
    z1: float
    retracted: bool           # filament pulled back during the move
    feed: float

    @property
    def length_xy(self) -> float:
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)


@dataclass
class EMove:
    """An E-only move: retraction (e < 0) or unretraction / prime (e > 0)."""
    line: int
    layer: int | None
    e: float
    feed: float
    nozzle_reached: float


@dataclass
class Program:
    header: dict[str, str] = field(default_factory=dict)
    segments: list[Segment] = field(default_factory=list)
    travels: list[Move] = field(default_factory=list)
    e_moves: list[EMove] = field(default_factory=list)
    layers: list[int] = field(default_factory=list)         # ;LAYER:n in order
    layer_lines: dict[int, int] = field(default_factory=dict)
    commands: list[tuple[int, str, dict[str, float]]] = field(default_factory=list)
    max_nozzle_target: float = 0.0
    max_bed_target: float = 0.0
    final_e: float = 0.0
    comments: list[tuple[int, str]] = field(default_factory=list)

    def layer_z(self) -> dict[int, float]:
        """The z of each layer's extrusions (the first extruding move's)."""
        out: dict[int, float] = {}
        for s in self.segments:
            if s.layer is not None and s.layer not in out:
                out[s.layer] = s.z
        return out

    def first(self, code: str) -> int | None:
        """Line number of the first command ``code`` (e.g. "M109")."""
        for line, c, _ in self.commands:
            if c == code:
                return line
        return None

    def by_type(self, t: str) -> list[Segment]:
        return [s for s in self.segments if s.type == t]

    @property
    def filament_mm(self) -> float:
        return sum(s.e for s in self.segments)


def parse_gcode(text: str) -> Program:
    prog = Program()
    x = y = z = math.nan
    e = 0.0
    feed = 0.0
    abs_xyz = True
    abs_e = True
    layer: int | None = None
    kind: str | None = None
    nozzle_target = bed_target = 0.0
    nozzle_reached = 0.0
    fan = 0
    retracted = 0.0           # mm of filament currently pulled back
    in_header = True
    for no, raw in enumerate(text.splitlines(), start=1):
        code, _, comment = raw.partition(";")
        comment = comment.strip()
        code = code.strip().upper()
        if comment:
            prog.comments.append((no, comment))
            if comment.startswith("LAYER:"):
                layer = int(comment[6:])
                prog.layers.append(layer)
                prog.layer_lines[layer] = no
                kind = None
            elif comment.startswith("TYPE:"):
                kind = comment[5:].strip()
            elif in_header and ":" in comment and not code:
                k, _, v = comment.partition(":")
                prog.header.setdefault(k.strip(), v.strip())
        if not code:
            continue
        in_header = False
        parts = code.split(None, 1)
        cmd = parts[0]
        words = {k: float(v) for k, v in _WORD.findall(parts[1] if len(parts) > 1 else "")}
        prog.commands.append((no, cmd, words))
        if cmd in ("G0", "G1"):
            if "F" in words:
                feed = words["F"]
            nx = words.get("X", 0.0 if not abs_xyz else x)
            ny = words.get("Y", 0.0 if not abs_xyz else y)
            nz = words.get("Z", 0.0 if not abs_xyz else z)
            if not abs_xyz:
                nx, ny, nz = x + nx, y + ny, z + nz
            ne = e
            if "E" in words:
                ne = words["E"] if abs_e else e + words["E"]
            de = ne - e
            moved_xy = ("X" in words or "Y" in words) and not (
                math.isclose(nx, x, abs_tol=1e-9) and math.isclose(ny, y, abs_tol=1e-9))
            if moved_xy and de > 1e-9:
                prog.segments.append(Segment(
                    no, layer, kind, x, y, nx, ny, nz, math.hypot(nx - x, ny - y), de, feed,
                    nozzle_reached, nozzle_target, bed_target, fan))
            elif moved_xy or ("Z" in words and not math.isclose(nz, z, abs_tol=1e-12)):
                if abs(de) > 1e-9:
                    prog.e_moves.append(EMove(no, layer, de, feed, nozzle_reached))
                    retracted = max(retracted - de, 0.0)
                prog.travels.append(Move(no, layer, x, y, z, nx, ny, nz, retracted > 1e-9, feed))
            elif abs(de) > 1e-9:
                prog.e_moves.append(EMove(no, layer, de, feed, nozzle_reached))
                retracted = max(retracted - de, 0.0)
            x, y, z, e = nx, ny, nz, ne
        elif cmd == "G90":
            abs_xyz = True
            abs_e = True
        elif cmd == "G91":
            abs_xyz = False
            abs_e = False
        elif cmd == "M82":
            abs_e = True
        elif cmd == "M83":
            abs_e = False
        elif cmd == "G92":
            if "E" in words:
                e = words["E"]
            if "X" in words:
                x = words["X"]
            if "Y" in words:
                y = words["Y"]
            if "Z" in words:
                z = words["Z"]
        elif cmd == "G28":
            if not any(k in words for k in "XYZ") or "X" in words:
                x = 0.0
            if not any(k in words for k in "XYZ") or "Y" in words:
                y = 0.0
            if not any(k in words for k in "XYZ") or "Z" in words:
                z = 0.0
        elif cmd in ("M104", "M109"):
            t = words.get("S", words.get("R", nozzle_target))
            nozzle_target = t
            prog.max_nozzle_target = max(prog.max_nozzle_target, t)
            if cmd == "M109":
                nozzle_reached = t
            else:
                nozzle_reached = min(nozzle_reached, t)
        elif cmd in ("M140", "M190"):
            bed_target = words.get("S", words.get("R", bed_target))
            prog.max_bed_target = max(prog.max_bed_target, bed_target)
        elif cmd == "M106":
            fan = int(words.get("S", 255))
        elif cmd == "M107":
            fan = 0
    prog.final_e = e
    return prog
