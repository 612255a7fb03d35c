"""The streaming state machine: G-code lines to a Marlin firmware, exactly once.

Works on any pyserial-like object (read, write, in_waiting, timeout).  The
design, and why each rule is safe, is written up in docs/printer.md; in short:

* every line goes out as ``N<n> <cmd>*<cs>``; Marlin accepts a number only
  if it is its last accepted number + 1, so a numbered line can never run
  twice however often it is (re)sent -- duplicates come only from text that
  runs *unnumbered* (a line whose 'N' noise turned into 'n', or the tail of a
  line cut by the RX drain Marlin does after a line error);
* safe mode keeps one line in flight, so there is never a line behind a
  refused one for the drain to cut;
* anything unexpected (a silent firmware, a Resend that is not for the line
  in flight, any Resend in fast mode) runs one *recovery*: a probe line Marlin
  must refuse (its answer "Resend: k" says exactly where the firmware is),
  then a *fence* -- an unnumbered unknown command whose echo proves every
  answer to earlier lines has arrived.  The lines sent but not accepted are
  then re-sent from k; lines whose ok came although Marlin never took their
  number ran unnumbered and get their number filled with a harmless M105.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

from serial.serialutil import SerialException, SerialTimeoutException

from .gcode import Job
from .log import Transcript
from .protocol import (Echo, Fatal, FirmwareError, LineError, Noise, Ok, Resend,
                       Start, Temps, Unknown, fence_line, fence_token, frame, parse_response,
                       probe_line)

READ_SLICE = 0.02        # port read timeout: how often the loop checks its clocks
FAST_WINDOW = 2          # lines in flight in fast mode (see docs: why 2)
RX_BUDGET = 127          # Marlin RX_BUFFER_SIZE 128, minus one
POLL_FILL = "M105"       # harmless filler / temperature poll


class LinkError(Exception):
    """A job-ending failure; str() is the user-facing message."""


class PortLost(LinkError):
    pass


class PrinterHalted(LinkError):
    pass


class NotResponding(LinkError):
    pass


class PrinterReset(LinkError):
    pass


@dataclass
class WireLine:
    n: int                     # line number on the wire
    text: str                  # command as sent
    job: int | None            # 0-based index into Job.commands; None for host lines
    kind: str                  # "job" | "poll" | "fill"
    framed: bytes
    acked: bool = False
    sends: int = 0


@dataclass
class Stats:
    sent: int = 0              # lines written (including resends)
    bytes_sent: int = 0
    resends: int = 0           # Resend requests seen
    recoveries: int = 0
    timeouts: int = 0
    fills: int = 0             # line numbers filled because their text already ran
    polls: int = 0
    anomalies: list[str] = field(default_factory=list)


class Listener:
    """Receives progress events; the default ignores them."""

    def on_line_done(self, job_index: int) -> None: ...

    def on_temps(self, temps: dict) -> None: ...

    def on_note(self, text: str) -> None: ...


@dataclass
class _Window:
    """Responses collected during a sync, until the fence echo."""
    resend: int | None = None
    first_error: LineError | None = None
    oks: list = field(default_factory=list)   # ("n", v) | ("bare",) | ("unnumbered",) | ("temps",) | ("unknown", text)


class Link:
    def __init__(self, port, *, fast: bool = False, timeout: float = 10.0,
                 max_inflight: int | None = None, rx_budget: int = RX_BUDGET,
                 temp_poll: float = 5.0, transcript: Transcript | None = None,
                 listener: Listener | None = None, clock=time.monotonic):
        self.port = port
        self.fast = fast
        self.timeout = timeout
        self.max_inflight = max_inflight or (FAST_WINDOW if fast else 1)
        self.rx_budget = rx_budget
        self.temp_poll = temp_poll
        self.log = transcript or Transcript(None)
        self.listener = listener or Listener()
        self.clock = clock
        self.stats = Stats()
        self.advanced = False          # firmware answers ADVANCED_OK
        self.temps: dict = {}
        try:
            if port.timeout != READ_SLICE:
                port.timeout = READ_SLICE
        except (SerialException, OSError, ValueError) as e:
            raise PortLost(f"cannot configure the port: {e}") from None
        self._rx = bytearray()
        self._lines: deque[str] = deque()
        self._quiet_since = clock()    # last meaningful line received or line sent
        self._heard = clock()          # last meaningful line received
        self._last_temps = 0.0
        self._last_poll = 0.0
        self._prev = None              # what the next "ok" belongs to (see _on_ok)
        self._last_error: LineError | None = None
        self._token = 0
        self._stale_fences: set[int] = set()
        # streaming state
        self.history: dict[int, WireLine] = {}
        self.next_n = 1
        self.send_ptr = 1
        self.max_sent = 0
        self.wire_done = 0             # wire lines [1, wire_done] all acknowledged
        self.inflight: deque[WireLine] = deque()
        self.inflight_bytes = 0
        self._await_clear = False      # safe mode: waiting for the ok after a Resend
        self.job: Job | None = None
        self._job_ptr = 0
        self._job_done: list[bool] = []
        self.done_upto = 0             # job lines [0, done_upto) all confirmed
        self.start_index = 0
        self._halt_seen_at: float | None = None
        self.sent_after_halt = 0

    # ================================================================== I/O
    def _write(self, text: str) -> None:
        data = text.encode("latin-1") + b"\n"
        try:
            self.port.write(data)
        except (SerialException, SerialTimeoutException, OSError) as e:
            raise PortLost(f"lost connection to the printer ({e})") from None
        self.stats.bytes_sent += len(data)
        self._quiet_since = self.clock()
        if self._halt_seen_at is not None:
            self.sent_after_halt += 1
        self.log.sent(text)

    def _read_some(self) -> None:
        try:
            waiting = self.port.in_waiting
            data = self.port.read(waiting or 1)
        except (SerialException, OSError, TypeError, AttributeError) as e:
            # pyserial raises TypeError/AttributeError from a port closed under it
            raise PortLost(f"lost connection to the printer ({e})") from None
        if not data:
            return
        self._rx += data
        while True:
            k = -1
            for sep in (b"\n", b"\r"):
                j = self._rx.find(sep)
                if j >= 0 and (k < 0 or j < k):
                    k = j
            if k < 0:
                break
            raw = bytes(self._rx[:k])
            del self._rx[:k + 1]
            text = raw.decode("latin-1").strip()
            if text:
                self._lines.append(text)

    def _next(self, deadline: float):
        """The next response, or None once ``deadline`` passes without one."""
        while not self._lines:
            if self.clock() >= deadline:
                return None
            self._read_some()
        line = self._lines.popleft()
        self.log.received(line)
        r = parse_response(line)
        self._common(r)
        return r

    def _common(self, r) -> None:
        """Handling every response gets, whatever the state."""
        if isinstance(r, Noise):
            return                      # garbage neither proves life nor changes state
        self._quiet_since = self._heard = self.clock()
        if isinstance(r, Fatal):
            self._halt(r.text)
        temps = r.temps if isinstance(r, (Temps, Ok)) and r.temps else None
        if temps:
            self.temps.update(temps)
            self._last_temps = self.clock()
            self.listener.on_temps(dict(self.temps))
        if isinstance(r, FirmwareError):
            self.listener.on_note(f"printer reports: {r.text}")
        if isinstance(r, Echo) and "cold extrusion" in r.text.lower():
            self.listener.on_note(f"printer reports: {r.text}")

    def _halt(self, first: str) -> None:
        """Stop at once; gather the rest of the firmware's last words briefly."""
        self._halt_seen_at = self.clock()
        messages = [first]
        end = self.clock() + 0.3
        while self.clock() < end:
            if not self._lines:
                try:
                    self._read_some()
                except PortLost:
                    break
                continue
            line = self._lines.popleft()
            self.log.received(line)
            r = parse_response(line)
            if isinstance(r, (Fatal, FirmwareError)) and r.text not in messages:
                messages.append(r.text)
        self.log.event("halted: " + "; ".join(messages))
        raise PrinterHalted("the printer stopped: " + "; ".join(messages))

    # ============================================================ handshake
    def connect(self, boot_wait: float = 3.0, quiet: float = 0.25, attempts: int = 3) -> None:
        """Wait for the (re)booting board, then number lines from 1.

        Opening the port resets most boards (DTR): the bootloader eats input
        for a second or two, then Marlin prints "start" and a banner.  Wait
        for that to settle (or for silence, for boards that do not reset),
        then send M110 N0 + probe + fence until the probe's "Resend: 1"
        proves the firmware counts from our line 1.  A silent port fails
        after ``attempts`` x 4.5 s at most.
        """
        t0 = self.clock()
        seen = False
        last = t0
        while True:
            now = self.clock()
            if now - t0 >= boot_wait or (seen and now - last >= quiet):
                break
            r = self._next(deadline=min(t0 + boot_wait, last + quiet) if seen else t0 + boot_wait)
            if r is not None and not isinstance(r, Noise):
                seen = True
                last = self.clock()
        self.log.event("handshake")
        for _ in range(attempts):
            try:
                w = self._sync([frame(0, "M110 N0")], None, timeout=min(self.timeout, 1.5))
            except (PrinterReset, NotResponding):
                continue                # a slow boot: its banner came late; try again
            if w.resend == 1:
                self.advanced = any(o[0] in ("n", "unnumbered") for o in w.oks)
                self.log.event(f"ready (advanced ok: {self.advanced})")
                return
        raise NotResponding("the printer does not answer (wrong port or baud rate, "
                            "or the firmware is not Marlin?)")

    # ============================================================== syncing
    def _sync(self, pre: list[str], expect: int | None, timeout: float,
              first_error: LineError | None = None, give_up: float | None = None) -> _Window:
        """Learn the firmware's position and collect every pending answer.

        ``expect``: the number a Resend already asked for, or None when the
        firmware's position is unknown -- then a probe asks for it.  Once the
        position is known a fence goes out; the sync ends at its echo.  The
        fence is sent only *after* a Resend arrived, because Marlin prints
        Resend after draining its RX buffer: a fence sent earlier, right
        behind the probe, would be drained with it.  Probes and fences lost
        anyway (drained by another refused line, merged into a line whose
        newline noise destroyed) are sent again after a short back-off; extra
        copies are harmless.  Raises NotResponding after ``give_up`` seconds
        (default 3 x ``timeout``) without a single meaningful line.
        """
        give_up = 3 * timeout if give_up is None else give_up
        for text in pre:
            self._write(text)
        w = _Window(resend=expect, first_error=first_error)
        mine: set[int] = set()

        def send_probe():
            self._write(probe_line(self.max_sent + 2))

        def send_fence():
            self._token += 1
            mine.add(self._token)
            self._write(fence_line(self._token))

        if expect is None:
            send_probe()
        else:
            send_fence()
        backoff = min(0.25, timeout / 2)
        started = self.clock()
        next_try = started + backoff
        while True:
            give_up_at = max(started, self._heard) + give_up
            r = self._next(deadline=min(next_try, give_up_at))
            if r is None:
                now = self.clock()
                if now >= give_up_at:
                    self.stats.timeouts += 1
                    self._stale_fences |= mine
                    raise NotResponding("the printer stopped responding")
                self._prev = None
                # Back off so a firmware that is merely slow (a full queue, long
                # moves) is not flooded; its RX buffer holds 128 bytes.
                if w.resend is None:
                    send_probe()
                else:
                    send_fence()
                backoff = min(backoff * 2, timeout)
                next_try = now + backoff
                continue
            if isinstance(r, Start):
                raise PrinterReset("the printer restarted (reset, power or watchdog)")
            if isinstance(r, LineError):
                w.first_error = w.first_error or r
                self._prev = None
            elif isinstance(r, Resend):
                if w.resend is not None and r.n != w.resend:
                    self.log.event(f"Resend {r.n} after Resend {w.resend}")
                w.resend = r.n
                self._prev = "resend"
                if not mine:
                    send_fence()
                    next_try = self.clock() + backoff
            elif isinstance(r, Unknown):
                tok = fence_token(r.command)
                if tok is not None:
                    self._prev = "fence"
                    if tok in mine and w.resend is not None:
                        self._stale_fences |= mine - {tok}
                        return w
                    self._stale_fences.discard(tok)
                else:
                    self._prev = ("unknown", r.command)
            elif isinstance(r, Ok):
                prev, self._prev = self._prev, None
                if prev in ("resend", "fence"):
                    continue
                if isinstance(prev, tuple):
                    w.oks.append(("unknown", prev[1]))
                elif r.temps:
                    w.oks.append(("temps",))
                elif r.n is not None:
                    w.oks.append(("n", r.n))
                elif r.advanced:
                    w.oks.append(("unnumbered",))
                else:
                    w.oks.append(("bare",))
            elif not isinstance(r, Noise):
                self._prev = None

    def _recover(self, reason: str, expect: int | None = None, count: bool = True) -> None:
        """Find out exactly where the firmware is, then continue from there.

        ``expect``: the line a Resend asked for.  After a Resend the firmware
        accepts nothing until it gets that number (every later line in flight
        has a higher one), so its position is known and final.
        """
        self.stats.recoveries += count
        self.log.event(f"recovery ({reason}); in flight: {[l.n for l in self.inflight]}")
        try:
            # a 2 s floor: a loaded host machine must not end a job for a hiccup
            w = self._sync([], expect, timeout=self.timeout, give_up=max(3 * self.timeout, 2.0),
                           first_error=self._last_error if expect is not None else None)
        except NotResponding:
            raise NotResponding(f"the printer stopped responding ({reason})") from None
        fw_last = w.resend - 1
        if fw_last > self.max_sent:
            raise LinkError(f"the printer expects line {w.resend} but only {self.max_sent} were sent "
                            "(was it reset, or is another program talking to it?)")

        # Lines the firmware accepted have run or will: they are done, ok or not.
        accepted = [self.history[k] for k in range(self.wire_done + 1, fw_last + 1)
                    if not self.history[k].acked]
        owed = deque(accepted)
        surplus = 0                    # oks of commands that ran without a line number
        for o in w.oks:
            if o[0] == "n":
                while owed and owed[0].n <= o[1]:
                    owed.popleft()
            elif o[0] == "unnumbered":
                surplus += 1
            elif o[0] == "temps":
                if owed and owed[0].text == POLL_FILL:
                    owed.popleft()     # else: the probe ran unnumbered (harmless M105)
            elif o[0] == "unknown":
                if owed and owed[0].text == o[1]:
                    owed.popleft()     # else: an unknown fragment, nothing ran
            else:
                if owed:
                    owed.popleft()
                else:
                    surplus += 1
        for l in accepted:
            self._ack(l)

        refused = [self.history[k] for k in range(fw_last + 1, self.max_sent + 1)]
        for l in refused:
            if l.acked:
                # an ok came for it, yet the firmware never took its number: it ran
                # unnumbered (noise turned its 'N' into 'n'); never run it again
                self._fill(l, "its ok came but the firmware never took its number")
        cands = [l for l in refused if not l.acked]
        if surplus and not cands:
            self.log.event(f"{surplus} ok(s) nothing could have caused; ignored")
        elif surplus:
            e = w.first_error
            if (cands and cands[0].n == fw_last + 1 and e is not None
                    and e.kind in ("checksum", "no_checksum")):
                cands = cands[1:]      # the line refused for its checksum did not run
            if len(cands) == surplus:
                for l in cands:
                    self._fill(l, "its tail ran unnumbered after Marlin's RX drain cut it")
                    self._mark_done(l)
                    self.stats.anomalies.append(
                        f"line {self._label(l)} ran out of order (an RX drain cut it and its tail ran); not re-sent")
            else:
                self.stats.anomalies.append(
                    f"{surplus} unnumbered command(s) ran during recovery; cannot tell which of "
                    f"{[self._label(l) for l in cands]}; re-sending them, so one may run twice "
                    "(for an absolute G0/G1 the repeat is a zero-length move)")
            self.listener.on_note(self.stats.anomalies[-1])
        self.inflight.clear()
        self.inflight_bytes = 0
        self.wire_done = min(self.wire_done, fw_last)
        self.send_ptr = fw_last + 1
        self._await_clear = False
        self.log.event(f"firmware at line {fw_last}; continuing from {self.send_ptr}")

    def _fill(self, l: WireLine, why: str) -> None:
        self.stats.fills += 1
        self.log.event(f"line N{l.n} ({l.text}) {why}: filling its number with {POLL_FILL}")
        self.history[l.n] = WireLine(l.n, POLL_FILL, l.job, "fill", frame(l.n, POLL_FILL).encode("latin-1"))

    # ============================================================ streaming
    def _label(self, l: WireLine) -> str:
        if l.job is not None and self.job is not None:
            return str(self.job.commands[l.job].index)
        return f"N{l.n}"

    def _new_line(self) -> WireLine | None:
        now = self.clock()
        if self._job_ptr < len(self.job.commands) and now - self._last_temps > self.temp_poll \
                and now - self._last_poll > self.temp_poll:
            self._last_poll = now
            text, job, kind = POLL_FILL, None, "poll"
            self.stats.polls += 1
        elif self._job_ptr < len(self.job.commands):
            c = self.job.commands[self._job_ptr]
            text, job, kind = c.text, self._job_ptr, "job"
            self._job_ptr += 1
        else:
            return None
        n = self.next_n
        self.next_n += 1
        line = WireLine(n, text, job, kind, frame(n, text).encode("latin-1"))
        self.history[n] = line
        return line

    def _fill_window(self) -> None:
        while True:
            if self.fast:
                if len(self.inflight) >= self.max_inflight:
                    return
            elif self.inflight or self._await_clear:
                return
            if self.send_ptr < self.next_n:
                line = self.history[self.send_ptr]
            else:
                line = self._new_line()
                if line is None:
                    return
            size = len(line.framed) + 1
            if self.inflight and self.inflight_bytes + size > self.rx_budget:
                return
            self._write(line.framed.decode("latin-1"))
            line.sends += 1
            self.stats.sent += 1
            self.inflight.append(line)
            self.inflight_bytes += size
            self.send_ptr += 1
            self.max_sent = max(self.max_sent, line.n)

    def _ack(self, line: WireLine) -> None:
        try:
            self.inflight.remove(line)
            self.inflight_bytes -= len(line.framed) + 1
        except ValueError:
            pass
        line.acked = True
        while (nxt := self.history.get(self.wire_done + 1)) is not None and nxt.acked:
            self.wire_done += 1
        self._mark_done(line)

    def _mark_done(self, line: WireLine) -> None:
        if line.job is None or self._job_done[line.job]:
            return
        self._job_done[line.job] = True
        while self.done_upto < len(self._job_done) and self._job_done[self.done_upto]:
            self.done_upto += 1
        self.listener.on_line_done(line.job)

    def _on_ok(self, r: Ok) -> None:
        prev, self._prev = self._prev, None
        if prev == "resend":
            self._await_clear = False  # clear to send the requested line
            return
        if prev == "fence":
            return
        head = self.inflight[0] if self.inflight else None
        if isinstance(prev, tuple):    # after 'echo:Unknown command: "<text>"'
            if head is not None and head.text == prev[1]:
                self._ack(head)        # our own command, unknown to this firmware
            return                     # else: a fragment of a cut line; nothing ran
        if r.temps:
            if head is not None and head.text == POLL_FILL:
                self._ack(head)
            return
        if r.n is not None:
            for l in list(self.inflight):
                if l.n <= r.n:
                    self._ack(l)       # earlier ones ran before it: their oks were lost
            return
        if head is not None:
            self._ack(head)
        else:
            self.log.event("ok with nothing in flight (ignored)")

    def _on_resend(self, r: Resend) -> None:
        self.stats.resends += 1
        self._prev = "resend"
        if (not self.fast and len(self.inflight) == 1 and self.inflight[0].n == r.n
                and not self._await_clear):
            # the common case: the one line in flight was refused; nothing can be
            # behind it, so resend it when the ok that follows Resend arrives
            line = self.inflight.popleft()
            self.inflight_bytes = 0
            self.send_ptr = line.n
            self._await_clear = True
            return
        self._recover(f"Resend: {r.n}", expect=r.n)

    def _handle(self, r) -> None:
        if isinstance(r, Ok):
            self._on_ok(r)
        elif isinstance(r, Resend):
            self._on_resend(r)
        elif isinstance(r, Unknown):
            tok = fence_token(r.command)
            if tok is not None:
                self._stale_fences.discard(tok)
                self._prev = "fence"
            else:
                self._prev = ("unknown", r.command)
        elif isinstance(r, Start):
            raise PrinterReset("the printer restarted in the middle of the job "
                               "(reset, power or watchdog); its queue and position are lost")
        elif isinstance(r, LineError):
            self._last_error = r       # Marlin prints it just before its Resend
            self._prev = None
        elif not isinstance(r, Noise):
            self._prev = None

    def stream(self, job: Job, start: int = 0) -> Stats:
        """Send job.commands[start:]; returns when the firmware took all of them."""
        self.job = job
        self.start_index = start
        self._job_ptr = start
        self._job_done = [i < start for i in range(len(job.commands))]
        self.done_upto = start
        self._last_temps = self.clock() if self.temps else 0.0
        while True:
            self._fill_window()
            finished = (self._job_ptr >= len(job.commands) and self.send_ptr >= self.next_n
                        and not self.inflight and not self._await_clear)
            if finished:
                # Prove the firmware took the last line (a line can vanish silently
                # when noise merges it into its neighbour).
                self._recover("end of job", count=False)
                if self.send_ptr >= self.next_n:
                    return self.stats
                continue
            r = self._next(deadline=self._quiet_since + self.timeout)
            if r is None:
                self.stats.timeouts += 1
                if self._await_clear and not self.inflight:
                    self._await_clear = False   # the ok after Resend was lost
                    self._prev = None
                    continue
                self._prev = None
                self._recover("no answer within the timeout")
                continue
            self._handle(r)

    # ============================================================= shutdown
    def shutdown(self, wait: float = 3.0) -> bool:
        """Heaters, fan and motors off (after Ctrl-C).  Best effort; True if acked.

        Sent unnumbered: Marlin accepts them whatever its line counter says,
        and they are idempotent, so sending them twice is harmless.
        """
        cmds = ["M104 S0", "M140 S0", "M107", "M84"]
        for _ in range(2):
            for c in cmds:
                self._write(c)
            oks = 0
            end = self.clock() + wait / 2
            while self.clock() < end and oks < len(cmds):
                try:
                    r = self._next(deadline=end)
                except PrinterHalted:
                    return False
                if isinstance(r, Ok):
                    oks += 1
            if oks >= len(cmds):
                return True
        return False

    # ============================================================ reporting
    def last_done_line(self) -> int:
        """1-based command line number of the last line confirmed (0: none)."""
        if self.job is None or self.done_upto == 0:
            return 0
        return self.job.commands[self.done_upto - 1].index

    def unconfirmed(self) -> list[int]:
        """Command line numbers sent but not confirmed."""
        if self.job is None:
            return []
        return [self.job.commands[l.job].index for l in self.inflight if l.job is not None]
