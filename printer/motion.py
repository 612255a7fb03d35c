"""What each command asks of the machine, read from the G-code: how long it
moves, whether it waits, and the machine state before a given line.

The link uses the durations to tell a lost ``ok`` from a printer that is
merely busy (docs/printer.md, "The ok that never comes"), and to say which
acknowledged moves may still have been in the planner when a job stopped;
the resume plan uses the state before a line to rebuild it after a reset.

Durations are *nominal*: length / feedrate, as if every move ran at its F
with no acceleration.  A real printer is slower (acceleration, junctions);
the link scales them by what it observes (PlannerModel).  Modal state
follows Marlin 2.1: G90/G91 set X Y Z *and* E absolute/relative, M82/M83
only E; G92 sets the logical position; G28 homes the axes it names (all if
none) to 0.
"""
from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass, field

_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?")
_HEAD = re.compile(r"\s*([GMT])\s*(\d+)")

# Commands that wait for the planner to empty, or for something of unknown
# length (heating, homing, probing, the user): while one runs, Marlin reads
# no serial, and only its "busy" keepalives and temperature reports show life.
_WAIT_UNKNOWN = {("G", 28), ("G", 29), ("G", 30), ("G", 33), ("G", 34), ("G", 35), ("G", 12),
                 ("G", 27), ("G", 60), ("G", 61), ("G", 76), ("G", 425), ("M", 0), ("M", 1),
                 ("M", 109), ("M", 190), ("M", 191), ("M", 303), ("M", 600), ("M", 125),
                 ("M", 24), ("M", 226), ("M", 48)}
_DRAIN = {("M", 400), ("M", 84), ("M", 18), ("M", 17)}   # wait for the planner, then quick


@dataclass(frozen=True)
class Motion:
    seconds: float | None     # nominal duration; None: unknown (heating, homing, ...)
    move: bool = False        # a block in the planner (G0-G3 that moves)
    waits: bool = False       # runs only once the planner is empty (G4, G28, M400, M109, ...)


INSTANT = Motion(0.0)


@dataclass(frozen=True)
class State:
    """The machine state a job expects before one of its lines."""
    hotend: float = 0.0       # last target set (M104/M109 S or R)
    bed: float = 0.0          # last target set (M140/M190)
    fan: float = 0.0          # M106 S (0..255); M107 = 0
    absolute: bool = True     # G90 / G91
    absolute_e: bool = True   # M82 / M83 (G90/G91 set it too)
    feed: float | None = None  # last F, mm/min
    x: float | None = None    # logical position; None until homed or set by G92
    y: float | None = None
    z: float | None = None
    e: float = 0.0
    homed: bool = False       # a G28 ran (the job relies on the position)
    printed: bool = False     # an extruding move ran: there is a part on the bed


class Machine:
    """Follows a job command by command (mutable: one pass over 100k lines must be quick)."""

    def __init__(self, state: State | None = None):
        s = state or State()
        self.__dict__.update({f: getattr(s, f) for f in State.__dataclass_fields__})

    def state(self) -> State:
        return State(**{f: getattr(self, f) for f in State.__dataclass_fields__})

    def apply(self, text: str) -> Motion:
        """Follow ``text``; what it asks of the machine."""
        t = text.upper()
        m = _HEAD.match(t)
        if not m:
            return INSTANT
        letter, code = m.group(1), int(m.group(2))
        w: dict[str, float | None] = {}
        for k, v in _WORD.findall(t, m.end()):       # (findall: a third faster than finditer)
            if k not in w:                              # the first of a repeated word counts
                w[k] = float(v) if v else None          # (the pattern's number has digits)
        if letter == "G" and code in (0, 1, 2, 3):
            return self._move(code, w)
        key = (letter, code)
        if key == ("G", 4):
            secs = (w.get("P") or 0.0) / 1000.0 if "P" in w else (w.get("S") or 0.0)
            return Motion(secs, waits=True)
        if key == ("G", 28):
            self.homed = True
            for a in [a for a in "XYZ" if a in w] or "XYZ":
                setattr(self, a.lower(), 0.0)
            return Motion(None, waits=True)
        if key == ("G", 92):
            named = [a for a in "XYZE" if a in w]
            for a in named or "XYZE":
                setattr(self, a.lower(), w.get(a) or 0.0)
            return INSTANT
        if key in (("G", 90), ("G", 91)):
            self.absolute = self.absolute_e = code == 90
            return INSTANT
        if key in (("M", 82), ("M", 83)):
            self.absolute_e = code == 82
            return INSTANT
        if key in (("M", 104), ("M", 109), ("M", 140), ("M", 190)):
            target = w.get("S", w.get("R"))
            if target is None:
                return INSTANT                 # no S/R: no target, no wait
            setattr(self, "hotend" if code in (104, 109) else "bed", target)
            return Motion(None, waits=True) if code in (109, 190) else INSTANT
        if key == ("M", 106):
            self.fan = 255.0 if w.get("S") is None else w["S"]
            return INSTANT
        if key == ("M", 107):
            self.fan = 0.0
            return INSTANT
        if key in _DRAIN:
            if key in (("M", 84), ("M", 18)) and "S" in w:
                return INSTANT                 # M84 S<n>: only sets the idle timeout
            return Motion(0.0, waits=True)
        if key in _WAIT_UNKNOWN:
            return Motion(None, waits=True)
        return INSTANT

    def _move(self, code: int, w: dict) -> Motion:
        if w.get("F"):
            self.feed = w["F"]
        d = {}
        for a in "XYZE":
            v = w.get(a)
            if v is None:
                continue
            rel = not (self.absolute_e if a == "E" else self.absolute)
            old = getattr(self, a.lower())
            base = 0.0 if old is None else old
            pos = base + v if rel else v
            setattr(self, a.lower(), None if (old is None and rel) else pos)
            d[a] = pos - base
        dx, dy, dz = d.get("X", 0.0), d.get("Y", 0.0), d.get("Z", 0.0)
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if code in (2, 3):
            length = _arc_length(dx, dy, dz, w, code) or length
        de = d.get("E", 0.0)
        if de > 0 and (dx or dy):
            self.printed = True
        if length == 0:
            length = abs(de)                   # an E-only move (retract, prime)
        if length == 0 or not self.feed:
            return INSTANT                     # zero-length moves are dropped by the planner
        return Motion(length / (self.feed / 60.0), move=True)


def _arc_length(dx: float, dy: float, dz: float, w: dict, code: int) -> float:
    """Length of a G2/G3 arc in the XY plane (I J centre, or R radius), helix included."""
    if w.get("I") is not None or w.get("J") is not None:
        i, j = w.get("I") or 0.0, w.get("J") or 0.0
        r = math.hypot(i, j)
        a0 = math.atan2(-j, -i)
        a1 = math.atan2(dy - j, dx - i)
        sweep = (a1 - a0 if code == 3 else a0 - a1) % (2 * math.pi)
        if sweep == 0:
            sweep = 2 * math.pi                # same start and end: a full circle
    elif w.get("R"):
        r = abs(w["R"])
        chord = math.hypot(dx, dy)
        if chord == 0 or chord > 2 * r:
            return 0.0
        sweep = 2 * math.asin(chord / (2 * r))
        if w["R"] < 0:
            sweep = 2 * math.pi - sweep
    else:
        return 0.0
    return math.hypot(r * sweep, dz)


def motions(texts, start: int = 0, state: State | None = None) -> list[Motion]:
    """One Motion per command, in order.

    ``state``: the state before ``texts[start]`` (state_before's, known already to a
    resume): only the commands from there on are followed, the earlier ones are
    INSTANT -- they are not sent.  On a 100k-line job a pass costs a second."""
    if state is None:
        m = Machine()
        return [m.apply(t) for t in texts]
    m = Machine(state)
    texts = list(texts)
    return [INSTANT] * start + [m.apply(t) for t in texts[start:]]


def state_before(texts, index: int) -> State:
    """The state the job expects before ``texts[index]`` (0-based)."""
    m = Machine()
    for t in texts[:index]:
        m.apply(t)
    return m.state()


# ======================================================================= planner
@dataclass
class _Block:
    job: int                  # 0-based job index
    nominal: float            # nominal seconds
    acked: float              # when its ok arrived
    end: float                # estimated end (an upper bound while ``scale`` is one)


@dataclass
class PlannerModel:
    """The host's picture of Marlin's planner: which acknowledged moves may not have run.

    Marlin acknowledges a move when it is *planned*, into a planner of
    ``capacity`` blocks (BLOCK_BUFFER_SIZE 16: 15 usable).  Moves run one
    after another, so block j has certainly finished once block j+capacity
    was acknowledged: at most ``capacity`` acknowledged moves can be
    unfinished.  Within that, a time estimate: a move ends its nominal
    duration times ``scale`` after the later of its ok and the end of the
    one before.  ``scale`` (real seconds per nominal second) starts at 1 (a
    real printer is never faster than its feedrates) and is replaced by what
    the ok stream proves: moves m..k-capacity ran between the oks of m and
    k, so scale <= (t_ok(k) - t_ok(m)) / their nominal time.  That bound
    only shrinks the estimate where the evidence is solid; with ADVANCED_OK
    the ok's P (free blocks) says exactly how many blocks are in the planner.
    """
    capacity: int = 15
    window: int = 200                      # moves in the throughput bound
    scale: float = 1.0
    blocks: deque = field(default_factory=deque)     # unfinished-or-unknown blocks, oldest first
    _hist: deque = field(default_factory=deque)      # (t_ok, cumulative nominal) per move
    _cum: float = 0.0

    def acked(self, job: int, nominal: float, t: float, since: float | None = None) -> None:
        """Move ``job`` was acknowledged: its ok read at ``t``, its line sent at ``since``.

        The firmware answered somewhere in between; a block known to end before
        ``since`` is dropped, not one that ends before ``t`` (a loaded host reads late,
        and what was in the planner when the firmware answered is what a reset then
        loses)."""
        since = t if since is None else min(since, t)
        self._cum += nominal
        self._hist.append((t, self._cum))
        if len(self._hist) > self.window + self.capacity + 1:
            self._hist.popleft()
        self._update_scale()
        prev = self.blocks[-1].end if self.blocks else t
        self.blocks.append(_Block(job, nominal, t, max(t, prev) + nominal * self.scale))
        self._settle(since)
        if len(self.blocks) > self.capacity:
            self._finished_by(t, len(self.blocks) - self.capacity)

    def occupancy(self, free: int, t: float, since: float | None = None) -> None:
        """ADVANCED_OK: the planner had ``capacity - free`` blocks when the firmware
        answered (between ``since`` and ``t``)."""
        self.capacity = max(self.capacity, free)
        held = self.capacity - free
        self._settle(t if since is None else min(since, t))
        if len(self.blocks) > held:
            self._finished_by(t, len(self.blocks) - held)
        for b in self.blocks:                  # those held are certainly not done yet
            b.end = max(b.end, t + 1e-6)

    def _update_scale(self) -> None:
        h = self._hist
        if len(h) <= self.capacity + 1:
            return
        t_k = h[-1][0]
        t_m, cum_before_m = h[0]
        i_done = len(h) - 1 - self.capacity    # the newest move certainly finished
        # nominal time of moves m+1..i_done (m's own duration may overlap its ok)
        ran = h[i_done][1] - cum_before_m
        if ran > 1e-9 and t_k > t_m:
            self.scale = (t_k - t_m) / ran

    def _finished_by(self, t: float, count: int) -> None:
        """The oldest ``count`` blocks had finished by ``t``; the rest started by then."""
        for _ in range(count):
            self.blocks.popleft()
        prev = t
        for b in self.blocks:                  # re-anchor: each ends at most its time after
            b.end = min(b.end, max(b.acked, prev) + b.nominal * self.scale)
            prev = b.end

    def _settle(self, t: float) -> None:
        while self.blocks and self.blocks[0].end <= t:
            self.blocks.popleft()

    def pending(self, t: float) -> list[int]:
        """Job indices of the acknowledged moves that may not have finished by ``t``."""
        return [b.job for b in self.blocks if b.end > t][-self.capacity:]

    def room_at(self, t: float) -> float:
        """When the planner has room for one more block (``t`` if it has now)."""
        ends = [b.end for b in self.blocks if b.end > t]
        if len(ends) < self.capacity:
            return t
        return ends[len(ends) - self.capacity]

    def drained_at(self, t: float) -> float:
        return max([t] + [b.end for b in self.blocks])
