"""Check a job against the machine's limits before the first byte is sent.

``check_job(job, limits, source=...)`` reads the job's commands as Marlin
would and raises JobError (nothing sent) at the first command that asks for
more than the machine allows: a heater target above its maximum or below
zero, or a move whose end point (for an arc: any point of it) leaves the
build volume.  ``limits_of(profile.printer)`` builds the limits from a
qr3d profile's printer settings (read by attribute name: this package does
not import qr3d_slice).

How commands are read:

* Positions are machine coordinates: G28 homes the axes it names (all
  when it names none) to 0 and clears their G92 offset (a firmware that
  leaves the head elsewhere after homing, e.g. at Z_SAFE_HOMING's XY point,
  is not modelled); G92 offsets the
  coordinates that follow; G90/G91 make X Y Z absolute/relative.  E is not
  a bounded axis, so E words, M82/M83 and G92 E are ignored.
* Until an axis is homed or set by G92 its position is unknown (after a
  connect the board has reset and believes it is wherever it booted).  An
  absolute coordinate on it is checked (that is where the firmware will go;
  the axes a move does not name do not move); a relative move or an arc
  from an unknown position cannot be bounded and is refused.  A G92 on an
  unknown axis is the user saying where the head is: it must be inside.
  Commands that move the head to a place of the firmware's choosing
  (probing, bed levelling, nozzle cleaning or parking, G61, motors off)
  make the position unknown again.
* Arcs (G2/G3) are bounded exactly: the points where the circle crosses
  the axis directions inside the swept angle, the start and the end, as
  Marlin's plan_arc draws them (I J or R form, P full circles).
* Refused outright, because the same file would do different things on
  different Marlin builds or the check could not follow it: G20 (inches),
  G18/G19 (arc planes), G5 (Bezier), G6, G38.x (probing), G53-G59
  (workspaces), G92.x, M92 (steps per mm), M206/M428 (home offsets), M211 S0
  (software endstops off), M302 P/S (cold extrusion allowed), M290
  (babystepping), M906/M907 (motor currents).  A line that starts with an
  axis word is taken as a move in the last motion mode (GCODE_MOTION_MODES);
  a command the check reads that gives a letter twice is refused (builds
  differ on which one counts).  Lower-case letters are read as upper-case,
  and a space may stand between a letter and its number, as in Marlin.
* Temperatures are taken as degrees Celsius whatever M149 says: in F or K
  the same number is a lower temperature, so the check errs on the safe side.

Speed: the G0/G1 lines, nearly all of a sliced job, are read with a few
regular expressions over the whole text and checked with numpy run by run
between the commands that change the state; only those commands are read
one by one.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import JobError
from .gcode import Job

EDGE_TOL = 1e-6     # mm: an end point exactly on the build volume's edge is inside (as the slicer)

AXES = "XYZ"
# the profile keys the limits come from (limits_of), named in messages
LIMIT_NAMES = {"nozzle": "printer.max_nozzle_c", "bed": "printer.max_bed_c",
               "X": "printer.bed_x_mm", "Y": "printer.bed_y_mm", "Z": "printer.height_mm"}


@dataclass(frozen=True)
class MachineLimits:
    max_nozzle_c: float
    max_bed_c: float
    x: tuple[float, float]      # the build volume, mm (machine coordinates: home is 0)
    y: tuple[float, float]
    z: tuple[float, float]

    def __post_init__(self):
        for name in ("max_nozzle_c", "max_bed_c"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"MachineLimits.{name} must be a finite number >= 0, not {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("x", "y", "z"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"MachineLimits.{name} must be (low, high) with low <= high, "
                                 f"not {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))

    def box(self) -> tuple[tuple[float, float], ...]:
        return (self.x, self.y, self.z)


def limits_of(printer_settings) -> MachineLimits:
    """The limits of a qr3d profile's printer settings (``profile.printer``; a
    whole profile is accepted too): ``max_nozzle_c``, ``max_bed_c`` and the
    build volume 0..``bed_x_mm`` x 0..``bed_y_mm`` x 0..``height_mm``."""
    p = getattr(printer_settings, "printer", printer_settings)
    return MachineLimits(max_nozzle_c=float(p.max_nozzle_c), max_bed_c=float(p.max_bed_c),
                         x=(0.0, float(p.bed_x_mm)), y=(0.0, float(p.bed_y_mm)),
                         z=(0.0, float(p.height_mm)))


# ---------------------------------------------------------------- reading words

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"          # Marlin's valid_float, read as strtof reads it
_HEAD = re.compile(r"[A-Z] *\d*(?:\.\d*)?")
_HEAD_PARTS = re.compile(r"([A-Z]) *(\d*)(\.\d*)?")
# every occurrence of an axis letter, with the value Marlin reads after it ('' for none)
_AXIS_VALUE = {a: re.compile(rf"{a} *({_NUM})?") for a in AXES}
_HEAD_BYTES = 8                 # heads are read from the first 8 bytes of a line (longer: one by one)
_WORD = re.compile(rf"([A-Z]) *({_NUM})?")

# categories of commands
IGNORE, LINEAR, STATE, STATELESS = 0, 1, 2, 3

_REFUSED = {
    "G20": "inch units are refused: Marlin honours G20 only in builds with INCH_MODE_SUPPORT, "
           "so the same file moves 25.4 times as far on one printer as on another; "
           "write millimetres (G21)",
    "G18": "arc planes other than XY are refused: only builds with CNC_WORKSPACE_PLANES honour "
           "G18/G19, so the arcs after it would move differently from build to build",
    "G5": "Bezier moves (G5) are refused: the check does not bound them",
    "G6": "direct stepper moves (G6) are refused: the check does not follow them",
    "G38": "probing moves (G38.x) are refused: where they stop is the probe's business",
    "G53": "workspace coordinate systems (G53-G59) are refused: they move the origin "
           "the check measures from",
    "M92": "steps per mm (M92) are refused: they change how far every millimetre moves, "
           "so no coordinate in the job could be checked",
    "M206": "home offsets (M206, M428) are refused: they move the origin the check measures from",
    "M290": "babystepping (M290) is refused: it moves Z behind the position the check follows",
    "M906": "motor currents (M906, M907) are refused: they are the firmware configuration's "
            "business",
}
for _c in ("G19",):
    _REFUSED[_c] = _REFUSED["G18"]
for _c in ("G54", "G55", "G56", "G57", "G58", "G59"):
    _REFUSED[_c] = _REFUSED["G53"]
_REFUSED["M428"] = _REFUSED["M206"]
_REFUSED["M907"] = _REFUSED["M906"]
_G92_SUB = ("what a G92 subcode does differs between Marlin builds (G92.1 clears the offsets, "
            "G92.9 sets the position directly, builds without subcodes read it as G92): refused")

# commands after which the firmware has put the head somewhere of its choosing
_LOSES_POSITION = {"G12", "G26", "G27", "G29", "G30", "G33", "G34", "G35", "G42", "G61", "G76",
                   "G425", "M48", "M18", "M84"}
_STATE = {"G0", "G1", "G2", "G3", "G28", "G90", "G91", "G92"} | _LOSES_POSITION
_TEMPERATURE = {"M104", "M109", "M140", "M190", "M303", "M145"}
_STATELESS = set(_REFUSED) | _TEMPERATURE | {"M211", "M302"}
_MOTION_LETTERS = set("XYZEFIJPQR")   # GCODE_MOTION_MODES: a line may start with one of these


def _head_of(text: str) -> tuple[str, str | None, int, int]:
    """(code such as 'G1' or '', subcode or None, category, length of the head)
    of an upper-case command (or its first bytes)."""
    m = _HEAD.match(text)
    if not m:
        return "", None, IGNORE, 0
    return (*_head(m.group(0)), m.end())


def _head(h: str) -> tuple[str, str | None, int]:
    """(code such as 'G1' or '' , subcode or None, category) of an upper-case head."""
    m = _HEAD_PARTS.fullmatch(h)
    letter, digits, sub = m.group(1), m.group(2), m.group(3)
    if letter in _MOTION_LETTERS:
        return letter, None, STATE
    if letter not in "GM" or not digits:
        return "", None, IGNORE          # T, S, N ...; a G or M without a number does nothing
    code = f"{letter}{int(digits)}"
    sub = sub[1:] if sub else None
    if code == "G92" and sub:
        return code, sub, STATELESS
    if code in ("G0", "G1"):
        return code, sub, LINEAR         # a subcode means nothing to G0/G1
    if code in _STATE:
        return code, sub, STATE
    if code in _STATELESS:
        return code, sub, STATELESS
    return code, sub, IGNORE


class _Problem(Exception):
    """A refusal at command ``at`` (0-based)."""

    def __init__(self, at: int, message: str):
        super().__init__(at, message)
        self.at, self.message = at, message


def _words(text: str, at: int, start: int) -> dict[str, float | None]:
    """The words of an upper-case command after its head (``start``):
    letter -> value (None: given without a value).  A letter twice is refused."""
    out: dict[str, float | None] = {}
    for letter, value in _WORD.findall(text, start):
        if letter in out:
            raise _Problem(at, f"{letter} is given twice: Marlin builds differ on which one counts")
        out[letter] = float(value) if value else None
    return out


def _fmt(v: float) -> str:
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s == "-0" else s


# ---------------------------------------------------------------- the check

def check_job(job: Job, limits: MachineLimits, *, source: str, start: int = 1) -> None:
    """Raise JobError at the first command of ``job`` that would take the printer
    beyond ``limits``; return None when every command is within them.

    ``start`` is the first command line that will be sent (``--resume-from-line``):
    the lines before it are not judged, but their state (G90/G91, G92 offsets,
    the position) is taken as the printer's when line ``start`` is sent, which is
    true of a board that kept running and what printer.resume's preamble rebuilds
    on one that reset.  ``source`` names the job in the message, which reads
    ``<source>: line N (file line M): <command>: <what is wrong>``.
    """
    commands = job.commands
    n = len(commands)
    first = max(start, 1) - 1
    if first >= n:
        return
    # upper case on bytes: str.upper() may change a length ('ß' -> 'SS'); parse_job
    # lets only ASCII through anyway
    up = "\n".join(c.text for c in commands).encode("ascii", "replace").upper().decode("ascii")
    if up.count("\n") != n - 1:
        raise ValueError("check_job: a command's text holds a line break")
    try:
        _Checker(up, limits, n).run(first)
    except _Problem as p:
        c = commands[p.at]
        raise JobError(f"{source}: line {c.index} (file line {c.source_line}): {c.text}: "
                       f"{p.message}") from None


class _Checker:
    def __init__(self, up: str, limits: MachineLimits, n: int):
        self.up, self.n, self.limits = up, n, limits
        self.b = np.frombuffer(up.encode("ascii", "replace"), dtype=np.uint8)
        self.newlines = np.flatnonzero(self.b == 10)
        self._lines: list[str] | None = None
        self._read_heads()
        self.box = limits.box()
        # machine position (NaN: unknown), G92 offset (logical = machine + shift), G91
        self.pos = [math.nan] * 3
        self.shift = [0.0] * 3
        self.relative = False

    def _read_heads(self) -> None:
        """self.cat (category of each line) and self.kind / self.info: the
        (code, subcode, category, head length) of each line is info[kind[i]].

        The first 8 bytes of each line, cut where the head's characters
        (letter, spaces, digits, '.') end, are a uint64 key; the few distinct
        keys are read by _head_of.  A line whose head fills the 8 bytes is
        read on its own."""
        W = _HEAD_BYTES
        starts = np.concatenate([[0], self.newlines + 1])
        padded = np.concatenate([self.b, np.full(W, 10, dtype=np.uint8)])
        win = np.lib.stride_tricks.sliding_window_view(padded, W)[starts]
        part = (win == 32) | ((win >= 48) & (win <= 57)) | (win == 46)
        part[:, 0] = True
        end = np.argmin(part, axis=1)
        end[np.isin(win[:, 0], np.frombuffer(b"XYZEFIJPQR", dtype=np.uint8))] = 1  # the letter says it
        whole = (end == 0)
        end[whole] = W
        win = np.where(np.arange(W) < end[:, None], win, 0).astype(np.uint8)
        keys = np.ascontiguousarray(win).view(np.uint64).ravel()
        uniq, kind = np.unique(keys, return_inverse=True)
        info = [_head_of(bytes(k).rstrip(b"\0").decode("ascii"))
                for k in uniq.view(np.uint8).reshape(-1, W)]
        kind = kind.astype(np.int64).ravel()
        for i in np.flatnonzero(whole).tolist():
            kind[i] = len(info)
            info.append(_head_of(self.line(i)))
        self.kind, self.info = kind, info
        self.cat = np.array([d[2] for d in info], dtype=np.int8)[kind]
        motion = np.array([d[0] in ("G0", "G1", "G2", "G3") for d in info])[kind]
        self.motion_lines = np.flatnonzero(motion)

    # -- the whole job

    def run(self, first: int) -> None:
        """Raise the _Problem of the earliest command from ``first`` on; the
        commands before it are followed for the state but not judged, except
        that a refused command anywhere is refused (its effect would last)."""
        cat = self.cat
        lin = np.flatnonzero(cat == LINEAR)
        problems = []
        # refusals and temperatures: order does not matter, the earliest wins
        for i in np.flatnonzero(cat == STATELESS).tolist():
            if i >= first or self.info[self.kind[i]][0] not in _TEMPERATURE:
                try:
                    self._stateless(i)
                except _Problem as p:
                    problems.append(p)
                    break
        if len(lin):
            p = self._axis_words(lin[lin >= first])
            if p is not None:
                problems.append(p)
        limit = min((p.at for p in problems), default=self.n)
        try:
            self._motion(first, lin, limit)
        except _Problem as p:
            problems.append(p)
        if problems:
            raise min(problems, key=lambda p: p.at)

    def line(self, i: int) -> str:
        if self._lines is None:
            self._lines = self.up.split("\n")
        return self._lines[i]

    def _axis_words(self, lin: np.ndarray) -> _Problem | None:
        """Read X Y Z of every line into self.values (NaN: not given); a
        _Problem for the first G0/G1 that gives an axis twice.

        Each axis is one regular expression over the whole text, one match
        per occurrence of its letter, so the k-th match belongs to the k-th
        such byte and its line is found by bisecting the line ends."""
        n = self.n
        self.values = []
        dup_at = n
        for a in AXES:
            found = _AXIS_VALUE[a].findall(self.up)
            where = np.flatnonzero(self.b == ord(a))
            assert len(found) == len(where)
            line = np.searchsorted(self.newlines, where)
            if "" in found:
                v = [float(x) if x else math.nan for x in found]
            else:
                v = list(map(float, found))
            values = np.full(n, math.nan)
            values[line] = v
            self.values.append(values)
            twice = np.zeros(n, dtype=bool)
            twice[line[1:][line[1:] == line[:-1]]] = True
            twice_lin = lin[twice[lin]]
            if len(twice_lin):
                dup_at = min(dup_at, int(twice_lin[0]))
        if dup_at < n:
            letter = next(a for a in AXES if self.line(dup_at).count(a) > 1)
            return _Problem(dup_at, f"{letter} is given twice: Marlin builds differ on which one counts")
        return None

    def _motion(self, first: int, lin: np.ndarray, limit: int) -> None:
        """Follow the position up to (not including) command ``limit``; judge
        the commands from ``first`` on."""
        state = np.flatnonzero(self.cat == STATE)
        state = state[state < limit]
        lin = lin[lin < limit]
        done = 0
        for k in state.tolist() + [limit]:
            upto = int(np.searchsorted(lin, k))
            if upto > done:
                self._linear_run(lin[done:upto], first)
                done = upto
            if k < limit:
                try:
                    self._state(k)
                except _Problem:
                    if k >= first:
                        raise

    # -- G0/G1 runs between state changes

    def _linear_run(self, idx: np.ndarray, first: int) -> None:
        """The G0/G1 lines ``idx`` (no state change among them); judged from ``first`` on."""
        if len(idx) <= 8:               # numpy's overhead is not worth it
            return self._linear_lines(idx.tolist(), first)
        worst = None                    # (position in run, axis, machine value)
        new_pos = list(self.pos)
        judged = idx >= first
        for a in range(3):
            v = self.values[a][idx]
            given = ~np.isnan(v)
            if not given.any():
                continue
            if self.relative:
                if math.isnan(self.pos[a]):
                    unknown = given & judged
                    if unknown.any():
                        at = int(np.argmax(unknown))
                        if worst is None or at < worst[0]:
                            worst = (at, a, None)
                    continue
                t = self.pos[a] + np.cumsum(np.where(given, v, 0.0))
            else:
                t = v - self.shift[a]
            lo, hi = self.box[a]
            bad = given & judged & ((t < lo - EDGE_TOL) | (t > hi + EDGE_TOL))
            if bad.any():
                at = int(np.argmax(bad))
                if worst is None or at < worst[0]:
                    worst = (at, a, float(t[at]))
            last = len(v) - 1 - int(np.argmax(given[::-1]))
            new_pos[a] = float(t[last])
        if worst is not None:           # the earliest line; on it, the first axis (X, Y, Z)
            at, a, value = worst
            i = int(idx[at])
            raise _Problem(i, self._unknown(a) if value is None else self._outside(a, value))
        self.pos = new_pos

    def _linear_lines(self, idx: list[int], first: int) -> None:
        """_linear_run, one line at a time."""
        pos, shift, values = self.pos, self.shift, self.values
        for i in idx:
            for a in range(3):
                v = float(values[a][i])
                if math.isnan(v):
                    continue
                if self.relative:
                    if math.isnan(pos[a]):
                        if i >= first:
                            raise _Problem(i, self._unknown(a))
                        continue
                    t = pos[a] + v
                else:
                    t = v - shift[a]
                lo, hi = self.box[a]
                if i >= first and not (lo - EDGE_TOL <= t <= hi + EDGE_TOL):
                    raise _Problem(i, self._outside(a, t))
                pos[a] = t

    def _single_linear(self, i: int, words: dict[str, float | None]) -> None:
        target = self._targets(i, words)
        for a in range(3):
            if target[a] is not None:
                self._inside(i, a, target[a], "the move ends at")
        for a in range(3):
            if target[a] is not None:
                self.pos[a] = target[a]

    def _targets(self, i: int, words) -> list[float | None]:
        """Machine end coordinates of the axes a move names (None: not named)."""
        out: list[float | None] = [None, None, None]
        for a, letter in enumerate(AXES):
            v = words.get(letter)
            if v is None:
                continue
            if self.relative:
                if math.isnan(self.pos[a]):
                    raise _Problem(i, self._unknown(a))
                out[a] = self.pos[a] + v
            else:
                out[a] = v - self.shift[a]
        return out

    def _inside(self, i: int, a: int, value: float, what: str) -> None:
        lo, hi = self.box[a]
        if not (lo - EDGE_TOL <= value <= hi + EDGE_TOL):
            raise _Problem(i, self._outside(a, value, what))

    def _outside(self, a: int, value: float, what: str = "the move ends at") -> str:
        lo, hi = self.box[a]
        letter = AXES[a]
        frame = " (machine coordinates)" if self.shift[a] else ""
        return (f"{what} {letter} {_fmt(value)} mm{frame}, outside the build volume "
                f"{letter} {_fmt(lo)} .. {_fmt(hi)} mm ({LIMIT_NAMES[letter]})")

    def _unknown(self, a: int) -> str:
        return (f"a relative move (G91) of {AXES[a]} from an unknown position cannot be checked: "
                f"home the axis (G28) or set its position (G92) first")

    # -- commands that change the state

    def _motion_mode(self, i: int) -> str:
        """The G0-G3 a line starting with an axis word repeats (GCODE_MOTION_MODES);
        G1 when there was none (Marlin then ignores the line: checking it is safe)."""
        k = int(np.searchsorted(self.motion_lines, i)) - 1
        return self.info[self.kind[self.motion_lines[k]]][0] if k >= 0 else "G1"

    def _state(self, i: int) -> None:
        code, _sub, _cat, head = self.info[self.kind[i]]
        text = self.line(i)
        if len(code) == 1:               # a line that starts with an axis word
            code, words = self._motion_mode(i), _words(text, i, 0)
        else:
            words = _words(text, i, head)
        if code in ("G0", "G1"):
            self._single_linear(i, words)
        elif code in ("G2", "G3"):
            self._arc(i, words, clockwise=code == "G2")
        elif code == "G90":
            self.relative = False
        elif code == "G91":
            self.relative = True
        elif code == "G28":
            named = [a for a in range(3) if AXES[a] in words] or [0, 1, 2]
            for a in named:
                if "O" in words and not math.isnan(self.pos[a]):
                    continue             # G28 O: only the axes not yet known
                self.pos[a], self.shift[a] = 0.0, 0.0
        elif code == "G92":
            for a, letter in enumerate(AXES):
                v = words.get(letter)
                if v is None:
                    continue
                if math.isnan(self.pos[a]):
                    # the user says where the head is: take it, if it is in the machine
                    self.shift[a] = 0.0
                    self._inside(i, a, v, "G92 sets the position to")
                    self.pos[a] = v
                else:
                    self.shift[a] = v - self.pos[a]
        else:
            if code == "G26":
                self._temperatures(i, code, words)
            if code in ("M18", "M84") and "S" in words:
                return                   # M84 S<seconds>: the idle timeout, nothing moves
            self.pos = [math.nan] * 3

    def _arc(self, i: int, words, clockwise: bool) -> None:
        if math.isnan(self.pos[0]) or math.isnan(self.pos[1]):
            raise _Problem(i, "an arc from an unknown X/Y position cannot be checked: "
                              "home (G28) or set the position (G92) first")
        target = self._targets(i, words)
        px, py = self.pos[0], self.pos[1]
        tx = px if target[0] is None else target[0]
        ty = py if target[1] is None else target[1]
        r = words.get("R")
        if r is not None:
            dx, dy = (tx - px) / 2, (ty - py) / 2
            length = math.hypot(dx, dy)
            if r == 0 or length == 0:
                raise _Problem(i, "an arc with R needs R != 0 and an end point other than its "
                                  "start: Marlin refuses it and does not move")
            e = -1.0 if clockwise ^ (r < 0) else 1.0
            h2 = (r - length) * (r + length)
            h = math.sqrt(h2) if h2 >= 0 else 0.0
            ox, oy = dx + (-dy) / length * e * h, dy + dx / length * e * h
        else:
            ox, oy = words.get("I") or 0.0, words.get("J") or 0.0
            if ox == 0 and oy == 0:
                raise _Problem(i, "an arc needs I/J (not both 0) or R: Marlin refuses it "
                                  "and does not move")
        cx, cy = px + ox, py + oy
        radius = math.hypot(ox, oy)
        rax, ray = -ox, -oy                          # centre -> start
        rtx, rty = tx - cx, ty - cy                  # centre -> end
        travel = math.atan2(rax * rty - ray * rtx, rax * rtx + ray * rty)
        if travel < 0:
            travel += 2 * math.pi
        if clockwise:
            travel -= 2 * math.pi
        if abs(travel) < 1e-6 and abs(px - tx) < 1e-6 and abs(py - ty) < 1e-6:
            travel = 2 * math.pi
        if (words.get("P") or 0) > 0:
            travel = 2 * math.pi                     # P full circles first
        z_still = target[2] is None or abs(target[2] - self.pos[2]) < 0.001   # False if Z unknown
        if abs(radius * travel) < 0.001 and z_still:
            return                                   # plan_arc: under 0.001 mm, no move at all
        xs, ys = [px, tx], [py, ty]
        a0 = math.atan2(ray, rax)
        for k in range(4):
            phi = k * math.pi / 2
            d = (phi - a0) % (2 * math.pi) if travel >= 0 else (a0 - phi) % (2 * math.pi)
            if d <= abs(travel) + 1e-9 or d >= 2 * math.pi - 1e-9:
                xs.append(cx + radius * math.cos(phi))
                ys.append(cy + radius * math.sin(phi))
        for a, vals in ((0, xs), (1, ys)):
            self._inside(i, a, min(vals), "the arc reaches")
            self._inside(i, a, max(vals), "the arc reaches")
        if target[2] is not None:
            self._inside(i, 2, target[2], "the arc ends at")
        self.pos[0], self.pos[1] = tx, ty
        if target[2] is not None:
            self.pos[2] = target[2]

    # -- refusals and temperatures (no state)

    def _stateless(self, i: int) -> None:
        code, _sub, _cat, head = self.info[self.kind[i]]
        if code == "G92":
            raise _Problem(i, _G92_SUB)
        if code in _REFUSED:
            raise _Problem(i, _REFUSED[code])
        words = _words(self.line(i), i, head)
        if code == "M211" and words.get("S") == 0:
            raise _Problem(i, "turning the software endstops off (M211 S0) is refused")
        if code == "M302" and ("P" in words or "S" in words):
            raise _Problem(i, "changing the cold extrusion protection (M302 P/S) is refused")
        if code in _TEMPERATURE:
            self._temperatures(i, code, words)

    def _temperatures(self, i: int, code: str, words) -> None:
        lim = self.limits
        nozzle = ("nozzle", lim.max_nozzle_c)
        bed = ("bed", lim.max_bed_c)
        checks: list[tuple[str, tuple[str, float]]] = []
        if code in ("M104", "M109"):
            checks = [("S", nozzle), ("R", nozzle), ("B", nozzle)]
        elif code in ("M140", "M190"):
            checks = [("S", bed), ("R", bed)]
        elif code == "M303":
            heater = words.get("E")
            if heater is None or heater >= 0:
                checks = [("S", nozzle)]
            elif heater == -1:
                checks = [("S", bed)]
        elif code in ("M145", "G26"):
            checks = [("H", nozzle), ("B", bed)]
        for letter, (what, maximum) in checks:
            v = words.get(letter)
            if v is None:
                continue
            if v < 0:
                raise _Problem(i, f"{what} target {_fmt(v)} °C is negative")
            if v > maximum:
                raise _Problem(i, f"{what} target {_fmt(v)} °C is above the printer's maximum "
                                  f"{_fmt(maximum)} °C ({LIMIT_NAMES[what]})")


__all__ = ["EDGE_TOL", "MachineLimits", "check_job", "limits_of"]
