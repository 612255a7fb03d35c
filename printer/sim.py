"""A Marlin 2.1-like firmware model for the simulated printer.

Pure logic driven by an external clock: ``Firmware.run(now)`` does everything
the firmware can do at real time ``now`` and returns when it next needs to
run.  The pyserial handler (protocol_sim.py) owns the byte wires, the thread
and the fault injection on the wire; this module models what Marlin does
with bytes that reached its RX buffer:

* the serial reader of queue.cpp: leading-space skip, 'N' required at the
  start, M110 exemption, line number checked before checksum, the three line
  errors each followed by an RX drain, "Resend: n" and "ok";
  unnumbered lines accepted as they are;
* a BUFSIZE-4 command queue read only while it has room and no command is
  executing (Marlin reads serial in its main loop, not while a command
  blocks), "ok" sent when a command has *executed* (a move is planned);
* a 16-block planner, moves taking length / feedrate in simulated time;
* heaters with a first-order thermal ramp, M109/M190 waits with 1 s
  temperature reports and 2 s "busy: processing" keepalives;
* the parser of parser.cpp (case-insensitive: GCODE_CASE_INSENSITIVE is on
  in 2.1), "Unknown command" echoes, ADVANCED_OK;
* EMERGENCY_PARSER (off by default, as in Marlin's Configuration_adv.h):
  M108, M112 and M410 acted on as their bytes arrive, even while a command
  blocks (M108 ends a heating wait);
* halt, thermal runaway, silent hang and disconnect faults after N lines;
  a drop of the port with the board still running, and a board reset that
  loses the planner, the queue and the line counter.

Every executed command is recorded, in order, with its line number.  A
reset *undoes* what had not physically happened yet: the entries from the
oldest move still in the planner on move to ``lost`` (the state commands
after it are undone too: the reset clears heaters, fan, modes, position).
"""
from __future__ import annotations

import math
import random
import re
from collections import deque
from dataclasses import dataclass
from typing import Callable

BOOT_BANNER = (
    "start",
    "echo:Marlin 2.1.2 (qr3d sim)",
    "echo: Last Updated: 2022-12-22 | Author: (Zortrax M200 Marlin build, simulated)",
    "echo:Compiled: Jan  1 2024",
    "echo: Free Memory: 2563  PlannerBufferBytes: 1488",
    "echo:Hardcoded Default Settings Loaded",
    "echo:SD init fail",
)

KNOWN_G = {0, 1, 4, 20, 21, 28, 90, 91, 92}
KNOWN_M = {17, 18, 73, 80, 81, 82, 83, 84, 92, 104, 105, 106, 107, 108, 109, 110, 112, 114, 115, 117,
           118, 119, 140, 190, 201, 203, 204, 205, 206, 220, 221, 400, 410, 500, 501, 502, 503, 999}

_PARAM = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))?")


@dataclass
class SimConfig:
    seed: int = 0
    # Simulated seconds per real second.  A bare sim:// is a dry run: moves,
    # heating and homing take no noticeable time (?speed=1 prints in real time).
    speed: float = 100000.0
    baud: int = 0                  # byte-rate emulation (0 = instantaneous wire)
    corrupt: float = 0.0           # host->firmware: P(one bit flipped) per line
    drop_ok: float = 0.0           # firmware->host: P(an "ok" line is lost)
    noise: float = 0.0             # firmware->host: P(a garbage line before a line)
    disconnect_after: int | None = None    # the port vanishes and the board dies with it
    drop_after: int | None = None      # the port vanishes (with that line's ok); the board runs on
    drop_reset: bool = False           # with drop_after: the ok goes out, then the board resets
                                       # and the port vanishes with it (native USB, power glitch)
    reset_after: int | None = None     # the board resets after that line (its ok is sent first)
    dtr_reset: bool = False            # re-opening the port of an existing board resets it (DTR)
    emergency_parser: bool = False     # EMERGENCY_PARSER: M108/M112/M410 act on arrival
    halt_after: int | None = None
    runaway_after: int | None = None
    hang_after: int | None = None      # firmware freezes silently (a crash without a message)
    advanced_ok: bool = False
    dup_tolerant: bool = False     # newer 2.1.x: a repeat of the last 2 numbers is dropped silently
    txblock: bool = True           # AVR TX_BUFFER_SIZE 0: printing blocks, so the drain
                                   # after a line error happens once the Error text is out
    boot: float = 0.05             # real seconds from open (board reset) to "start"
    name: str | None = None
    ambient: float = 25.0
    rx_size: int = 128
    bufsize: int = 4
    planner_blocks: int = 16
    home_s: float = 2.0            # simulated G28 duration
    residency_s: float = 2.0       # TEMP_RESIDENCY_TIME (shortened)


@dataclass(frozen=True)
class Executed:
    n: int | None                  # validated line number, None if the line was unnumbered
    text: str                      # the command as parsed (no N, no checksum)
    known: bool
    t: float                       # simulated time
    session: int = 0               # which opening of the port it ran under (0: the first)


@dataclass
class Heater:
    temp: float
    target: float = 0.0
    tau: float = 15.0              # seconds (simulated)

    def advance(self, dt: float, ambient: float) -> None:
        goal = self.target if self.target > 0 else ambient
        self.temp = goal + (self.temp - goal) * math.exp(-dt / self.tau)


def strtol(s: str) -> int:
    """C strtol(s, nullptr, 10): leading spaces, sign, digits; 0 if none."""
    m = re.match(r"\s*([-+]?\d+)", s)
    return int(m.group(1)) if m else 0


@dataclass
class _Running:
    """The command being executed (Marlin's advance() is blocking)."""
    n: int | None
    buffer: str
    text: str
    letter: str
    code: int
    params: dict
    known: bool
    phase: int = 0
    until: float = 0.0             # simulated time
    next_report: float = 0.0
    next_busy: float = 0.0
    reached_at: float | None = None


class Firmware:
    def __init__(self, cfg: SimConfig, out: Callable[[bytes], float], t0: float):
        self.cfg = cfg
        self._out = out                  # schedules bytes to the host, returns end time
        self.t0 = t0
        self.boot_at = t0 + cfg.boot
        self.booted = False
        self.rng = random.Random(cfg.seed * 7919 + 17)
        # serial reader
        self.rx = bytearray()
        self.rx_overflow = 0
        self.buf: list[str] = []
        self.state = 0                   # 0 normal, 1 EOL comment/overflow, 4 escape
        self.last_N = 0
        self.queue: deque[tuple[str, int | None]] = deque()
        self.current: _Running | None = None
        self.busy_until = 0.0            # real time: TX still printing (txblock)
        self.pending_drain = False
        # machine
        self.blocks: deque[tuple[float, int]] = deque()   # (end, index in executed) of planned moves
        self.last_end = 0.0
        self.planner_started = False
        self.planner_idle_sim = 0.0
        self.underruns = 0
        self.pos = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self.feed = 1500.0 / 60.0
        self.relative = False
        self.relative_e = False
        self.hotend = Heater(cfg.ambient, tau=15.0)
        self.bed = Heater(cfg.ambient, tau=40.0)
        self.t_sim_last = 0.0
        self.sim_now = 0.0
        # records
        self.executed: list[Executed] = []
        self.lost: list[Executed] = []   # executed, then undone by a reset (see module doc)
        self.resets = 0
        self.session = 0
        self.lines_done = 0              # executed commands that came numbered
        self._fired: set[str] = set()    # one-shot faults already triggered
        self._ep = bytearray()           # the emergency parser's current line
        self.heat_break = False          # M108 arrived during a heating wait
        self.stats = {"lines": 0, "line_errors": 0, "unnumbered": 0, "rx_overflow": 0,
                      "received_after_halt": 0, "oks_dropped": 0, "drained": 0}
        self.drained: list[bytes] = []   # what each RX drain threw away (when anything)
        self.halted = False
        self.vanish_at: float | None = None   # disconnect: real time the port disappears
        self.dead = False
        self.detached = False            # the port vanished: output goes nowhere
        self.port = None                 # the sim:// Serial running it (set by protocol_sim):
                                         # the host's settings (baudrate, write_timeout)

    # ------------------------------------------------------------------ time
    def sim(self, now: float) -> float:
        return (now - self.t0) * self.cfg.speed

    def real(self, t_sim: float) -> float:
        # a hair late, so that sim(real(t)) >= t despite float rounding
        return self.t0 + t_sim / self.cfg.speed + 1e-7

    def _thermal(self, now: float) -> None:
        s = self.sim(now)
        dt = s - self.t_sim_last
        if dt > 0:
            self.hotend.advance(dt, self.cfg.ambient)
            self.bed.advance(dt, self.cfg.ambient)
            self.t_sim_last = s

    # ---------------------------------------------------------------- output
    def emit(self, line: str) -> None:
        if self.cfg.noise and self.rng.random() < self.cfg.noise:
            # garbage, never a protocol line: the host's assumption is that lines may be
            # lost on the way back, not forged into an ok or a Resend (a random "rs1..."
            # or "ok" would be: 1 in 10,000 of these was, before the '#')
            junk = bytes(self.rng.choice(b"abcdefghijklmnopqrstuvwxyz0123456789 #$%&\x80\xfe\xff")
                         for _ in range(self.rng.randint(1, 20)))
            self._send(b"\xfe#" + junk + b"\n")
        if line.startswith("ok") and self.cfg.drop_ok and self.rng.random() < self.cfg.drop_ok:
            self.stats["oks_dropped"] += 1
            return
        self._send(line.encode("latin-1") + b"\n")

    def _send(self, data: bytes) -> None:
        if self.detached:
            return                       # the port is gone: nobody hears it
        end = self._out(data)
        if self.cfg.txblock:
            self.busy_until = max(self.busy_until, end)

    def temp_report(self) -> str:
        h, b = self.hotend, self.bed
        return (f"T:{h.temp:.2f} /{h.target:.2f} B:{b.temp:.2f} /{b.target:.2f} "
                f"@:{127 if h.target > h.temp else 0} B@:{127 if b.target > b.temp else 0}")

    # ----------------------------------------------------------------- input
    def receive(self, data: bytes) -> None:
        """Bytes that reached the UART; a full RX ring drops the rest."""
        if self.halted or self.dead:
            self.stats["received_after_halt"] += data.count(b"\n")
            return
        if self.cfg.emergency_parser and self.booted:
            self._emergency(data)
        room = self.cfg.rx_size - len(self.rx)
        if len(data) > room:
            self.rx_overflow += len(data) - room
            self.stats["rx_overflow"] += len(data) - room
            data = data[:max(room, 0)]
        self.rx += data

    def _emergency(self, data: bytes) -> None:
        """EMERGENCY_PARSER: Marlin's serial ISR watches every byte for M108/M112/M410
        (a line number in front is allowed) and acts at once, whatever blocks."""
        for b in data:
            if b in b"\r\n":
                m = re.match(r"\s*(?:N-?\d+\s*)?M(108|112|410)(?!\d)", self._ep.decode("latin-1"))
                self._ep.clear()
                if not m:
                    continue
                if m.group(1) == "108":
                    r = self.current
                    if r is not None and r.letter == "M" and r.code in (109, 190):
                        self.heat_break = True     # wait_for_heatup = false
                elif m.group(1) == "112":
                    self._kill(None)
                    return
                else:
                    self._drop_planner(self.sim_now)   # quickstop: the planner is emptied
            elif len(self._ep) < 96:
                self._ep.append(b)

    def wants_input(self) -> bool:
        """True when the reader would consume newly arrived bytes now."""
        return (self.booted and not self.halted and not self.dead and self.current is None
                and len(self.queue) < self.cfg.bufsize and not self.pending_drain)

    # ------------------------------------------------------------------ loop
    def run(self, now: float) -> float | None:
        """Do everything possible at real time ``now``; return the next wake-up."""
        self.sim_now = self.sim(now)
        if self.dead or self.halted:
            return None
        if not self.booted:
            if now < self.boot_at:
                self.rx.clear()              # the bootloader swallows input
                return self.boot_at
            self.booted = True
            self.rx.clear()
            self._send(b"\x00\xfe\xff\x1b")  # reset garbage
            for line in BOOT_BANNER:
                self.emit(line)
        for _ in range(10000):               # bounded: returns long before in practice
            if now < self.busy_until:
                return self.busy_until
            if self.pending_drain:
                # bytes that had arrived behind the refused line: a host that keeps one
                # line in flight never has a job line there (the tests check it)
                if self.rx:
                    self.stats["drained"] += len(self.rx)
                    self.drained.append(bytes(self.rx))
                self.rx.clear()              # while (read_serial() != -1);
                self.pending_drain = False
                self.emit(f"Resend: {self.last_N + 1}")
                self.emit("ok")
                continue
            self._thermal(now)
            if self.current is None:
                self._read_serial()
                if self.pending_drain:
                    continue
                if not self.queue:
                    return None
                buffer, n = self.queue.popleft()
                self.current = self._parse(buffer, n)
            wake = self._step(now)
            if wake is not None:
                return wake
            if self.dead or self.halted:
                return None
            if not self.booted:
                return self.boot_at          # it reset: the bootloader runs first
        return now + 0.001

    def _read_serial(self) -> None:
        """GCodeQueue::get_serial_commands(), one pass over what is in RX."""
        while self.rx and len(self.queue) < self.cfg.bufsize:
            c = chr(self.rx.pop(0))
            if c in "\n\r":
                line = "".join(self.buf)
                self.buf.clear()
                self.state = 0
                if not line:
                    continue
                self.stats["lines"] += 1
                self._line_done(line.split("\0", 1)[0])
                if self.pending_drain:
                    return
            else:
                self._stream_char(c)

    def _stream_char(self, c: str) -> None:
        if self.state == 1:
            return
        if self.state >= 4:
            self.state -= 4
        elif c == "\\":
            self.state += 4
            return
        elif c == ";":
            self.state = 1
            return
        if c == "\x08":
            if self.buf:
                self.buf.pop()
            return
        self.buf.append(c)
        if len(self.buf) >= 95:          # MAX_CMD_SIZE - 1
            self.state = 1

    def _line_done(self, line: str) -> None:
        command = line.lstrip(" ")
        n = None
        if command.startswith("N"):
            m110 = "M110" in command
            npos = command
            if m110:
                k = command.find("N", 4)
                if k >= 0:
                    npos = command[k:]
            gcode_n = strtol(npos[1:])
            if gcode_n != self.last_N + 1 and not m110:
                if self.cfg.dup_tolerant and self.last_N - 1 <= gcode_n <= self.last_N:
                    return                  # "we got two - oops!": dropped silently
                return self._line_error("Line Number is not Last Line Number+1, Last Line: ")
            star = command.rfind("*")
            if star < 0:
                return self._line_error("No Checksum with line number, Last Line: ")
            cs = 0
            for ch in command[:star]:
                cs ^= ord(ch) & 0xFF
            if strtol(command[star + 1:]) != cs:
                return self._line_error("checksum mismatch, Last Line: ")
            self.last_N = gcode_n
            n = gcode_n
        else:
            self.stats["unnumbered"] += 1
        self.queue.append((line, n))

    def _line_error(self, msg: str) -> None:
        self.stats["line_errors"] += 1
        self.buf.clear()
        self.state = 0
        self.emit(f"Error:{msg}{self.last_N}")
        self.pending_drain = True        # drained once the Error text is out (txblock)

    # --------------------------------------------------------------- execute
    def _parse(self, buffer: str, n: int | None) -> _Running:
        p = buffer.lstrip(" ")
        if p[:1] in ("N", "n") and len(p) > 1 and (p[1].isdigit() or p[1] in "+-"):
            i = 2
            while i < len(p) and p[i].isdigit():
                i += 1
            p = p[i:].lstrip(" ")
        star = p.find("*", 1)
        if star >= 0:
            p = p[:star].rstrip(" ")
        text = p
        letter = p[:1].upper()
        rest = p[1:].lstrip(" ")
        m = re.match(r"\d+", rest)
        if letter not in ("G", "M", "T") or not m:
            return _Running(n, buffer, text, "?", 0, {}, False)
        code = int(m.group(0))
        params: dict[str, float | None] = {}
        for pm in _PARAM.finditer(rest[m.end():]):
            v = pm.group(2)
            params.setdefault(pm.group(1).upper(), float(v) if v not in (None, "", "+", "-") else None)
        known = (letter == "G" and code in KNOWN_G) or (letter == "M" and code in KNOWN_M) or letter == "T"
        return _Running(n, buffer, text, letter, code, params, known)

    def _planned(self, s: float) -> int:
        while self.blocks and self.blocks[0][0] <= s:
            self.blocks.popleft()
        return len(self.blocks)

    def _step(self, now: float) -> float | None:
        """Advance the running command; None when it finished (ok sent)."""
        r = self.current
        s = self.sim(now)
        ok_sent = False
        if r.letter == "?" or not r.known:
            self.emit(f'echo:Unknown command: "{r.text}"')
        elif r.letter == "G" and r.code in (0, 1):
            wait = self._move(r, s)
            if wait is not None:
                return self._blocked(r, s, wait)
        elif r.letter == "G" and r.code in (4, 28) or (r.letter == "M" and r.code in (84, 18, 400)):
            if r.phase == 0:
                if self._planned(s):
                    return self._blocked(r, s, self.blocks[-1][0])
                r.phase = 1
                if r.code == 28:
                    r.until = s + self.cfg.home_s
                elif r.code == 4:
                    p = r.params
                    r.until = s + ((p.get("P") or 0) / 1000.0 if "P" in p else (p.get("S") or 0))
                else:
                    r.until = s
            if s < r.until:
                return self._blocked(r, s, r.until)
            if r.code == 28:
                for k in [k for k in ("X", "Y", "Z") if k in r.params] or ("X", "Y", "Z"):
                    self.pos[k] = 0.0
        elif r.letter == "G" and r.code == 90:
            self.relative = self.relative_e = False
        elif r.letter == "G" and r.code == 91:
            self.relative = self.relative_e = True
        elif r.letter == "G" and r.code == 92:
            for k in self.pos:
                if r.params.get(k) is not None:
                    self.pos[k] = r.params[k]
        elif r.letter == "M" and r.code == 82:
            self.relative_e = False
        elif r.letter == "M" and r.code == 83:
            self.relative_e = True
        elif r.letter == "M" and r.code in (104, 109, 140, 190):
            # M104/M140 set a target; M109/M190 set it and wait for it.
            heater = self.hotend if r.code in (104, 109) else self.bed
            target = r.params.get("S", r.params.get("R"))
            if r.phase == 0 and target is not None:
                heater.target = target
            r.phase = 1
            if r.code in (109, 190):
                wait = self._heat_wait(r, s, heater)
                if wait is not None:
                    return wait
        elif r.letter == "M" and r.code == 105:
            self.emit("ok " + self.temp_report())
            ok_sent = True
        elif r.letter == "M" and r.code == 110:
            if r.params.get("N") is not None:
                self.last_N = int(r.params["N"])
        elif r.letter == "M" and r.code == 112:
            self._kill(None)
            return None
        elif r.letter == "M" and r.code == 114:
            p = self.pos
            self.emit(f"X:{p['X']:.2f} Y:{p['Y']:.2f} Z:{p['Z']:.2f} E:{p['E']:.2f} Count X:0 Y:0 Z:0")
        elif r.letter == "M" and r.code == 115:
            self.emit("FIRMWARE_NAME:Marlin 2.1.2 (qr3d sim) SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin "
                      "PROTOCOL_VERSION:1.0 MACHINE_TYPE:Zortrax M200 EXTRUDER_COUNT:1")
        self._finish(r, s, ok_sent)
        return None

    def _blocked(self, r: _Running, s: float, until_sim: float) -> float:
        # HOST_KEEPALIVE_FEATURE: "busy: processing" every 2 s while a handler blocks
        if r.next_busy == 0.0:
            r.next_busy = s + 2.0
        elif s >= r.next_busy:
            self.emit("echo:busy: processing")
            r.next_busy = s + 2.0
        return self.real(min(until_sim, r.next_busy))

    def _heat_wait(self, r: _Running, s: float, heater: Heater) -> float | None:
        if heater.target <= 0:
            return None
        if self.heat_break:              # M108 through the emergency parser
            self.heat_break = False
            return None
        if r.next_report == 0.0:
            r.next_report = s + 1.0
        if abs(heater.temp - heater.target) <= 1.0:
            if r.reached_at is None:
                r.reached_at = s
            if s - r.reached_at >= self.cfg.residency_s:
                return None
        if s >= r.next_report:
            w = max(0.0, self.cfg.residency_s - (s - r.reached_at)) if r.reached_at is not None else None
            self.emit(self.temp_report() + (f" W:{w:.0f}" if w is not None else " W:?"))
            r.next_report = s + 1.0
        return self._blocked(r, s, min(r.next_report, s + 0.25))

    def _move(self, r: _Running, s: float) -> float | None:
        """Plan a G0/G1; returns the simulated time to retry when the planner is full."""
        if self._planned(s) >= self.cfg.planner_blocks - 1:
            return self.blocks[0][0]
        p = r.params
        if p.get("F"):
            self.feed = p["F"] / 60.0
        delta = {}
        for k in ("X", "Y", "Z", "E"):
            v = p.get(k)
            if v is None:
                continue
            rel = self.relative_e if k == "E" else self.relative
            new = self.pos[k] + v if rel else v
            delta[k] = new - self.pos[k]
            self.pos[k] = new
        d = math.sqrt(sum(delta.get(k, 0.0) ** 2 for k in ("X", "Y", "Z")))
        if d == 0:
            d = abs(delta.get("E", 0.0))
        if d == 0 or self.feed <= 0:
            return None                  # zero-length moves are dropped by the planner
        start = max(s, self.last_end)
        if self.planner_started and self.last_end < s:
            self.planner_idle_sim += s - self.last_end
            self.underruns += 1
        self.planner_started = True
        self.last_end = start + d / self.feed
        self.blocks.append((self.last_end, len(self.executed)))   # _finish logs it next
        return None

    def _finish(self, r: _Running, s: float, ok_sent: bool) -> None:
        self.current = None
        self.executed.append(Executed(r.n, r.text, r.known, s, self.session))
        c = self.cfg
        drop = (r.n is not None and c.drop_after is not None and self.lines_done + 1 >= c.drop_after
                and "drop" not in self._fired)
        if drop and not c.drop_reset:
            # the port vanishes as this line runs: its ok is lost with it; the board runs on
            self._fired.add("drop")
            self.detached = True
            self.vanish_at = self.real(s)
        if not ok_sent:
            if self.cfg.advanced_ok:
                adv = ""
                if r.buffer.startswith("N"):
                    m = re.match(r"N([-+]?\d*)", r.buffer)
                    adv = f" N{m.group(1)}"
                free = self.cfg.planner_blocks - self._planned(s) - 1
                self.emit(f"ok{adv} P{free} B{self.cfg.bufsize - len(self.queue) - 1}")
            else:
                self.emit("ok")
        if drop and c.drop_reset:
            # the ok went out; then the board resets and takes its USB port with it
            self._fired.add("drop")
            self.detached = True
            self.vanish_at = self.real(s)
            self.reset(s)
        if r.n is not None:
            self.lines_done += 1
            k = self.lines_done
            if c.runaway_after is not None and k >= c.runaway_after:
                self._kill("Thermal Runaway, system stopped! Heater_ID: 0")
            elif c.halt_after is not None and k >= c.halt_after:
                self._kill(None)
            elif c.hang_after is not None and k >= c.hang_after:
                self.halted = True           # no message, no more answers
            elif c.disconnect_after is not None and k >= c.disconnect_after:
                self.dead = True                 # lines from now on are lost
                self.vanish_at = self.real(s)
            elif c.reset_after is not None and k >= c.reset_after and "reset" not in self._fired:
                self._fired.add("reset")
                self.reset(s)

    # ----------------------------------------------------------- resets, ports
    def _drop_planner(self, s: float) -> None:
        """Planner blocks not finished by ``s`` never run: they, and everything logged
        after the first of them, are undone."""
        self._planned(s)
        if self.blocks:
            i0 = self.blocks[0][1]
            self.lost += self.executed[i0:]
            del self.executed[i0:]
        self.blocks.clear()
        self.last_end = s

    def reset(self, s: float) -> None:
        """The board resets at simulated time ``s`` (watchdog, brown-out, DTR): the
        planner's unfinished moves, the queue, the RX buffer, heaters, position and the
        line counter are gone; it boots again and prints its banner."""
        self._drop_planner(s)
        self.resets += 1
        self.rx.clear()
        self.buf.clear()
        self.state = 0
        self.queue.clear()
        self.current = None
        self.pending_drain = False
        self.heat_break = False
        self.last_N = 0
        self.hotend.target = self.bed.target = 0.0
        self.pos = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self.feed = 1500.0 / 60.0
        self.relative = self.relative_e = False
        self.halted = self.dead = False
        self.booted = False
        self.boot_at = self.real(s) + self.cfg.boot
        self.planner_started = False

    def attach(self, out: Callable[[bytes], float], now: float) -> None:
        """A new opening of the port reaches this board (see protocol_sim.Serial.open).

        The board ran on while nobody listened: catch up to ``now`` with its output
        going nowhere, then talk to the new port.  With ``dtr_reset`` opening the port
        resets the board, as the DTR pulse does on boards with a USB-serial chip."""
        self.detached = True
        for _ in range(1000):
            wake = self.run(now)
            if wake is None or wake > now:
                break
        self.detached = False
        self.vanish_at = None
        self._out = out
        self.busy_until = now
        self.session += 1
        if self.cfg.dtr_reset:
            self.reset(self.sim(now))

    def _kill(self, reason: str | None) -> None:
        if reason:
            self.emit(f"Error:{reason}")
        self.emit("Error:Printer halted. kill() called!")
        self.halted = True
        self.hotend.target = self.bed.target = 0.0

    # --------------------------------------------------------------- reports
    @property
    def planner_idle_s(self) -> float:
        """Real seconds the planner sat empty between its first and last move."""
        return self.planner_idle_sim / self.cfg.speed
