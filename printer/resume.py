"""Where a resumed job starts, and what the host sends first.

``plan_resume(job, start, board, temps, z_unmoved)`` decides from what the
handshake learnt (link.Board) and, for a board that kept running, its
heater targets (one M105):

* the board did not reset: its line counter names the last command it took
  (link.wire_number is the same in every run), so the job continues right
  after it, whatever line was in flight when the link died; nothing else is
  sent if its heaters still hold the job's targets;
* the board reset (or its heaters are off: stopped with Ctrl-C, or by
  another program): the job starts with ``start`` -- the line the failed run
  advised, which already counts the planner's lost moves -- after a
  preamble that rebuilds the state the job expects there (docs/printer.md,
  "Resuming").  The position is lost, and homing Z would drive the nozzle
  into the part on a printer that homes Z at the bed, so once the job has
  printed something the host homes X and Y only and sets Z with G92 to the
  last height -- only when the caller confirms that nothing moved
  (``z_unmoved``); otherwise it refuses, before sending any of the job.

Raises JobError when the job cannot be resumed as asked.
"""
from __future__ import annotations

from dataclasses import dataclass

from .errors import JobError
from .gcode import Job
from .link import Board
from .motion import State, state_before

HELD_MAX = 64          # lines a board can hold beyond an advised resume line (planner, queue, slack)
Z_HOP = 2.0            # mm the nozzle is lifted off the part before X and Y are homed
Z_FEED = 600           # mm/min
TRAVEL_FEED = 3000     # mm/min


@dataclass(frozen=True)
class ResumePlan:
    first: int                  # command line (1-based) streaming starts with
    preamble: tuple[str, ...]   # host lines sent before it
    board_reset: bool           # the board had reset (its planner, position, heaters lost)
    skipped: int                # lines from ``start`` on that the running board already had
    note: str                   # what the host does, for the user
    state: State | None = None  # the job's state before ``first`` (None: nothing to send)


def _num(v: float) -> str:
    return f"{v:.5f}".rstrip("0").rstrip(".") or "0"


def _heaters_hold(temps: dict, state: State) -> bool:
    """The board's targets are the ones the job set (those it set above 0)."""
    for want, key in ((state.hotend, "T"), (state.bed, "B")):
        if want > 0:
            got = temps.get(key, (None, None))[1]
            if got is None or abs(got - want) > 1.0:
                return False
    return True


def preamble(state: State, z_unmoved: bool, *, start: int, why: str) -> list[str]:
    """Lines that rebuild ``state`` on a board that lost it (JobError if Z cannot be trusted)."""
    lines: list[str] = []
    homing: list[str] = []
    if state.bed > 0:
        lines.append(f"M140 S{_num(state.bed)}")
    if state.hotend > 0:
        lines.append(f"M104 S{_num(state.hotend)}")
    if state.homed and state.printed:
        if not z_unmoved:
            z = f"{_num(state.z)} mm" if state.z is not None else "its last height"
            raise JobError(
                f"--resume-from-line {start}: {why}, so the printer no longer knows where the head "
                "is, and there is a part on the bed: homing Z could drive the nozzle into it. If "
                "the head and the bed have not moved since the job stopped, confirm it "
                f"(StreamOptions(z_unmoved=True)): the host then homes X and Y only and sets Z to {z} "
                "with G92. Otherwise this print cannot be resumed safely")
        if state.z is None:
            raise JobError(f"--resume-from-line {start}: {why}, and the job's height before line "
                           f"{start} is unknown (no absolute Z since homing), so Z cannot be restored")
        # lift off the part (relative to the height we vouch for) before heating and homing
        lines += [f"G92 Z{_num(state.z)}", "G91", f"G1 Z{_num(Z_HOP)} F{Z_FEED}", "G90"]
        homing = ["G28 X Y"]
        if state.x is not None and state.y is not None:
            homing.append(f"G0 X{_num(state.x)} Y{_num(state.y)} F{TRAVEL_FEED}")
        homing.append(f"G1 Z{_num(state.z)} F{Z_FEED}")
    elif state.homed:
        homing = ["G28"]               # nothing printed yet: homing every axis is safe
        if state.z is not None:
            homing.append(f"G0 Z{_num(state.z)} F{Z_FEED}")
        if state.x is not None and state.y is not None:
            homing.append(f"G0 X{_num(state.x)} Y{_num(state.y)} F{TRAVEL_FEED}")
    if state.bed > 0:
        lines.append(f"M190 S{_num(state.bed)}")
    if state.hotend > 0:
        lines.append(f"M109 S{_num(state.hotend)}")
    lines += homing
    lines.append("G90" if state.absolute else "G91")      # G90/G91 set E's mode too: M82/M83 after
    lines.append("M82" if state.absolute_e else "M83")
    lines.append(f"G92 E{_num(state.e)}")
    if state.feed:
        lines.append(f"G1 F{_num(state.feed)}")
    if state.fan > 0:
        lines.append(f"M106 S{_num(state.fan)}")
    return lines


def plan_resume(job: Job, start: int, board: Board, temps: dict, z_unmoved: bool = False) -> ResumePlan:
    texts = [c.text for c in job.commands]
    total = len(texts)
    if not board.reset:
        took = board.last_command
        if took < start - 1:
            raise JobError(
                f"--resume-from-line {start}: the printer did not reset, and the last line it took is "
                f"command line {took} (its line counter: N{board.last_line}); lines {took + 1}-{start - 1} "
                f"would never run. Resume with --resume-from-line {took + 1}, or reset the printer "
                "(power it off and on) to start from another line")
        if took > start - 1 + HELD_MAX:
            raise JobError(
                f"--resume-from-line {start}: the printer did not reset, and it has taken lines up to "
                f"{took} (its line counter: N{board.last_line}), more than a stopped job leaves in a "
                f"printer; is its counter from another job? If it is this job, resume with "
                f"--resume-from-line {took + 1}; else reset the printer (power it off and on)")
        first = took + 1
        skipped = first - start
        held = (f"it had taken lines up to {took}" if skipped > 0 else "it has every line before it")
        if first > total:
            return ResumePlan(first, (), False, skipped,
                              f"the printer did not reset and had taken every line of the job "
                              f"(up to {took}): nothing to send")
        state = state_before(texts, first - 1)
        where = f"resuming at line {first} of {total} (file line {job.commands[first - 1].source_line})"
        if _heaters_hold(temps, state):
            return ResumePlan(first, (), False, skipped,
                              f"{where}: the printer did not reset ({held}); continuing as it is", state)
        why = "the printer did not reset, but its heaters are off (stopped with Ctrl-C, or by another program?)"
        pre = preamble(state, z_unmoved, start=start, why=why)
        return ResumePlan(first, tuple(pre), False, skipped, f"{where}: {why}; {_says(state, pre)}", state)
    state = state_before(texts, start - 1)
    why = "the printer has reset (its planner, position and heaters were lost)"
    pre = preamble(state, z_unmoved, start=start, why=why)
    where = f"resuming at line {start} of {total} (file line {job.commands[start - 1].source_line})"
    return ResumePlan(start, tuple(pre), True, 0, f"{where}: {why}; {_says(state, pre)}", state)


def _says(state: State, pre: list[str]) -> str:
    """The preamble in words."""
    parts = []
    heat = [f"{n} {_num(t)}" for n, t in (("nozzle", state.hotend), ("bed", state.bed)) if t > 0]
    if heat:
        parts.append("re-heating (" + ", ".join(heat) + ")")
    if "G28 X Y" in pre:
        parts.append(f"homing X and Y, Z set to {_num(state.z)} mm as you confirmed nothing moved")
    elif "G28" in pre:
        parts.append("homing (nothing is printed yet)")
    parts.append("restoring modes, extruder position" + (" and fan" if state.fan > 0 else ""))
    return ", ".join(parts) + " first"
