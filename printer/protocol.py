"""Marlin host protocol: line framing and response parsing.

Pure functions only; no I/O.  The streaming state machine (link.py) builds on
these.  Formats follow Marlin 2.1 (queue.cpp, language.h):

    host -> firmware   N<n> <cmd>*<xor checksum of "N<n> <cmd>">
    firmware -> host   ok | ok N<n> P<planner free> B<queue free> (ADVANCED_OK)
                       Error:checksum mismatch, Last Line: <n>   then
                       Resend: <n+1>                               then ok
"""
from __future__ import annotations

import re
from dataclasses import dataclass

# Marlin's MAX_CMD_SIZE is 96 and it stops storing at MAX_CMD_SIZE - 1, so a
# framed line (without its newline) must stay below 95 characters.
MAX_LINE = 94

# An unnumbered command no Marlin implements: it answers
# 'echo:Unknown command: "M8888 Q<token>"' and "ok".  Because the firmware
# executes its queue in order, seeing that echo proves every response to
# everything sent before it has already arrived.  Its digits are chosen so no
# single flipped bit turns it into a real command (no 9 or 3: they flip to ';').
FENCE_CODE = "M8888"


def checksum(text: str) -> int:
    """XOR of all bytes of ``text`` (the part of the line before '*')."""
    c = 0
    for b in text.encode("latin-1"):
        c ^= b
    return c


def frame(n: int, cmd: str) -> str:
    """The numbered, checksummed line for command ``cmd`` (no newline)."""
    body = f"N{n} {cmd}"
    return f"{body}*{checksum(body)}"


def probe_line(n: int) -> str:
    """A numbered line Marlin always rejects, so it answers with Resend.

    The caller picks ``n`` above every number sent so far: Marlin checks the
    number before the checksum and answers 'Line Number is not Last Line
    Number+1' with 'Resend: <last+1>' -- the firmware's exact position.  (A
    number at or just below the last accepted one is silently dropped by newer
    2.1.x builds, which is why the probe never reuses one.)  The checksum is
    -1, which no uint8 checksum equals: should noise turn the number into the
    expected one, the line is still refused; should noise make it unnumbered,
    it runs as a harmless M105.
    """
    return f"N{n} M105*-1"


def fence_line(token: int) -> str:
    return f"{FENCE_CODE} Q{token}"


# --------------------------------------------------------------------------
# responses


@dataclass(frozen=True)
class Ok:
    n: int | None = None          # ADVANCED_OK: line number of the executed command
    planner_free: int | None = None
    queue_free: int | None = None
    temps: dict | None = None      # "ok T:.." (the M105 answer)
    advanced: bool = False


@dataclass(frozen=True)
class Resend:
    n: int


@dataclass(frozen=True)
class LineError:
    """A line the firmware refused; Marlin follows it with Resend and ok."""
    kind: str                      # checksum | line_number | no_checksum | no_line_number
    last_line: int | None
    text: str


@dataclass(frozen=True)
class Fatal:
    """The firmware stopped (kill(), thermal protection, stopped state)."""
    text: str


@dataclass(frozen=True)
class FirmwareError:
    """Any other 'Error:' line: reported, not fatal on its own."""
    text: str


@dataclass(frozen=True)
class Busy:
    text: str


@dataclass(frozen=True)
class Unknown:
    """echo:Unknown command: "<cmd>" -- Marlin sends ok right after it."""
    command: str


@dataclass(frozen=True)
class Echo:
    text: str


@dataclass(frozen=True)
class Temps:
    temps: dict


@dataclass(frozen=True)
class Start:
    pass


@dataclass(frozen=True)
class Noise:
    """Anything unrecognised (boot garbage, line noise, banner lines)."""
    text: str


Response = Ok | Resend | LineError | Fatal | FirmwareError | Busy | Unknown | Echo | Temps | Start | Noise

# Whole lines only: garbage that happens to start "rs1..." or "ok ..." is not an answer.
# The host trusts an ok or a Resend (a forged ok makes it believe a line was taken),
# so it takes only what Marlin prints.
_RESEND = re.compile(r"^(?:Resend|rs)\s*:?\s*N?\s*(\d+)\s*$", re.IGNORECASE)
_OK_FIELD = re.compile(r"^[NPB]-?\d+$")
_LAST_LINE = re.compile(r"Last Line:\s*(-?\d+)")
_TEMP = re.compile(r"(?<![A-Za-z@])(T\d?|B|C|P|A|R):\s*(-?\d+(?:\.\d*)?)(?:\s*/\s*(-?\d+(?:\.\d*)?))?")
_ADV_N = re.compile(r"\bN(-?\d+)")
_ADV_P = re.compile(r"\bP(\d+)")
_ADV_B = re.compile(r"\bB(\d+)")
_UNKNOWN = re.compile(r'Unknown command:\s*"?(.*?)"?\s*$')
# Noise may hit the fence on its way out ("M8889 Q7"): its echo still proves the
# ordering, so match loosely; a mangled token just reads as some other fence.
_FENCE = re.compile(r"^[Mm]\s*8\d{3}\s*Q(\d+)$")
_JUNK = re.compile(r"^[^\x20-\x7e]+")

# Lower-case fragments of messages after which Marlin is dead or stopped.
_FATAL = (
    "kill() called",
    "printer halted",
    "system stopped",            # Thermal Runaway / MINTEMP / MAXTEMP / Heating failed
    "thermal runaway",
    "mintemp",
    "maxtemp",
    "heating failed",
    "thermal malfunction",
    "printer stopped due to errors",
    "emergency stop",
)

_LINE_ERRORS = (
    ("checksum mismatch", "checksum"),
    ("line number is not last line number+1", "line_number"),
    ("no checksum with line number", "no_checksum"),
    ("no line number with checksum", "no_line_number"),
    ("format error", "format"),
)


def parse_temperatures(text: str) -> dict[str, tuple[float, float | None]]:
    """{'T': (current, target), 'B': (...), 'T0': ...} from a Marlin report.

    Handles "T:210.0 /210.0 B:60.0 /60.0 @:127 B@:0", "ok T:25 /0 ...",
    " T:183.6 E:0 W:?" and multi-extruder "T0:.. T1:..".  Power fields (@:,
    B@:) and W: are not temperatures and are skipped.
    """
    out: dict[str, tuple[float, float | None]] = {}
    for m in _TEMP.finditer(text):
        key, cur, tgt = m.group(1), m.group(2), m.group(3)
        # "B@:0" is power, guarded by the lookbehind on the next char below
        end = m.end(1)
        if end < len(text) and text[end] == "@":
            continue
        if key in out:
            continue
        out[key] = (float(cur), float(tgt) if tgt is not None else None)
    return out


def fence_token(command: str) -> int | None:
    """Token of a fence echo ('M8888 Q12' -> 12), else None."""
    m = _FENCE.match(command.strip())
    return int(m.group(1)) if m else None


def parse_response(line: str) -> Response:
    """Classify one line received from the firmware."""
    # Boot garbage often shares a line with what follows it ("\xfe\xffstart").
    s = _JUNK.sub("", line).strip()
    low = s.lower()
    if not s:
        return Noise(s)
    if low == "ok" or low.startswith("ok "):
        rest = s[2:]
        temps = parse_temperatures(rest) if "T:" in rest else None
        if temps:
            return Ok(temps=temps)
        if not all(_OK_FIELD.match(f) for f in rest.split()):
            return Noise(s)
        n = _ADV_N.search(rest)
        p = _ADV_P.search(rest)
        b = _ADV_B.search(rest)
        if p or b or n:
            return Ok(n=int(n.group(1)) if n else None,
                      planner_free=int(p.group(1)) if p else None,
                      queue_free=int(b.group(1)) if b else None,
                      advanced=bool(p and b))
        return Ok()
    m = _RESEND.match(s)
    if m:
        return Resend(int(m.group(1)))
    if low.startswith("error:") or low.startswith("!!"):
        body = s.split(":", 1)[1].strip() if low.startswith("error:") else s[2:].strip()
        lb = body.lower()
        if any(f in lb for f in _FATAL):
            return Fatal(body)
        for needle, kind in _LINE_ERRORS:
            if needle in lb:
                ll = _LAST_LINE.search(body)
                return LineError(kind, int(ll.group(1)) if ll else None, body)
        return FirmwareError(body)
    if "kill() called" in low or "printer halted" in low:
        return Fatal(s)
    if low.startswith("echo:"):
        body = s[5:].strip()
        lb = body.lower()
        if lb.startswith("busy:"):
            return Busy(body)
        m = _UNKNOWN.search(body)
        if m and lb.startswith("unknown command"):
            return Unknown(m.group(1))
        return Echo(body)
    if low.startswith("busy:"):
        return Busy(s)
    if low == "start":
        return Start()
    if "T:" in s or s.startswith("B:"):
        temps = parse_temperatures(s)
        if temps:
            return Temps(temps)
    return Noise(s)


def format_temps(temps: dict) -> str:
    """'T:210/210 B:60/60' for the progress line."""
    parts = []
    for key in sorted(temps, key=lambda k: (k != "T", k != "B", k)):
        cur, tgt = temps[key]
        parts.append(f"{key}:{cur:.0f}" + (f"/{tgt:.0f}" if tgt is not None else ""))
    return " ".join(parts)
