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
  number ran unnumbered and get their number filled with a harmless M105;
* a lost ok is noticed as soon as the printer's silence is no longer
  explained by what it holds (motion.PlannerModel: the moves in its planner,
  timed from the G-code), not after the whole --timeout;
* line numbers are a fixed function of the command line (wire_number), so a
  host that reconnects to a board that did not reset can read, from the
  board's own line counter, exactly which command it took last.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

from serial.serialutil import SerialException, SerialTimeoutException

from .gcode import Job
from .log import Transcript
from .motion import Motion, PlannerModel, State, motions
from .protocol import (Echo, Fatal, FirmwareError, LineError, Noise, Ok, Resend,
                       Start, Temps, Unknown, fence_line, fence_token, frame, parse_response,
                       probe_line)

READ_SLICE = 0.02        # port read timeout: how often the loop checks its clocks
FINE_SLICE = 0.002       # ... while a deadline is nearer than READ_SLICE (an ok is due)
FAST_WINDOW = 2          # lines in flight in fast mode (see docs: why 2)
RX_BUDGET = 127          # Marlin RX_BUFFER_SIZE 128, minus one
DRAIN_AFTER = 38         # bytes of Marlin's shortest refusal ("Error:checksum mismatch, Last
                         # Line: 0"): an AVR board drains its RX buffer only once it is out
POLL_FILL = "M105"       # harmless filler / temperature poll
POLL_EVERY = 300         # a numbered M105 before command lines 1, 301, 601, ...
ANSWER_BYTES = 96        # bytes of the longest answer to a line (a refusal and its Resend)
COUNTER_PROBE = 99_999_999   # probe number above any line counter: asks a board where it is
RTO_MIN = 0.002          # floor of the ok allowance beyond the printer's own time (s)
HEAT_WAITS = ("M109", "M190")


def slot_before(line: int) -> bool:
    """Whether a poll (numbered M105) goes right before command line ``line`` (1-based)."""
    return (line - 1) % POLL_EVERY == 0


def wire_number(line: int) -> int:
    """The line number command line ``line`` (1-based) always goes out with.

    Numbering is a fixed function of the command line, in every run: M110 N0,
    the poll before line 1 is N1, line 1 is N2, ... with one poll number before
    every POLL_EVERY lines.  A resumed run renumbers the firmware (M110) so that
    its first line gets the same number.  So a board's line counter names the
    last command it took (last_command), whichever run sent it.
    """
    return line + 1 + (line - 1) // POLL_EVERY


def last_command(n: int) -> int:
    """The last command line (1-based, 0: none) whose number is <= ``n``: wire_number's inverse."""
    if n < 1:
        return 0
    block, off = divmod(n - 1, POLL_EVERY + 1)
    return block * POLL_EVERY + off         # off 0 is the poll: the block before ends there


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
    t_sent: float = 0.0        # last time it was written
    tx_end: float = 0.0        # earliest its last byte can reach the printer (byte rate)
    motion: Motion | None = None   # what the firmware does with it (job lines; None: instant)


@dataclass
class Stats:
    sent: int = 0              # lines written (including resends)
    bytes_sent: int = 0
    resends: int = 0           # Resend requests seen
    recoveries: int = 0
    timeouts: int = 0
    fills: int = 0             # line numbers filled because their text already ran
    polls: int = 0
    early: int = 0             # syncs started because an ok was overdue (before --timeout)
    late: int = 0              # ... of which the ok had only been late (not a recovery)
    anomalies: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Board:
    """What the handshake learnt about the board before renumbering it."""
    reset: bool                # it reset: a "start" banner came, or its line counter was 0
    last_line: int             # its line counter (the last number it accepted)

    @property
    def last_command(self) -> int:
        """The command line its counter names (meaningful only if it did not reset)."""
        return last_command(self.last_line)


class Listener:
    """Receives progress events; the default ignores them."""

    def on_line_done(self, job_index: int) -> None: ...

    def on_temps(self, temps: dict) -> None: ...

    def on_note(self, text: str) -> None: ...


@dataclass
class _Window:
    """Responses collected during a sync, until the fence echo (or the Resend
    that settled it: ``settled``)."""
    resend: int | None = None
    first_error: LineError | None = None
    oks: list = field(default_factory=list)   # ("n", v) | ("bare",) | ("unnumbered",) | ("temps",) | ("unknown", text)
    settled: bool = False


class Link:
    def __init__(self, port, *, fast: bool = False, timeout: float = 10.0,
                 max_inflight: int | None = None, rx_budget: int = RX_BUDGET,
                 transcript: Transcript | None = None,
                 listener: Listener | None = None, clock=time.monotonic):
        self.port = port
        self.fast = fast
        self.timeout = timeout
        self.max_inflight = max_inflight or (FAST_WINDOW if fast else 1)
        self.rx_budget = rx_budget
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
        self._slice = READ_SLICE
        try:                           # 10 bits a byte; the wire is busy until _tx_free
            self._byte_time = 10.0 / float(port.baudrate)
        except (AttributeError, TypeError, ValueError, ZeroDivisionError):
            self._byte_time = 0.0
        self._tx_free = 0.0
        self._behind = 0               # fast mode: oks in a row that came a line late
        self._behind_limit = 3
        self._rx = bytearray()
        self._lines: deque[str] = deque()
        self._quiet_since = clock()    # last meaningful line received or line sent
        self._heard = clock()          # last meaningful line received
        self._alive = clock()          # last line from a running firmware (not its boot)
        self._waiting: tuple | None = None  # (line, its sending, last life, longest silence)
        self._prev = None              # what the next "ok" belongs to (see _on_ok)
        # per recovery settled without a fence and counted lost, its unanswered lines
        # (the last 64: late oks come soon); a late ok of one moves its count to late
        self._maybe_late: deque[frozenset[int]] = deque(maxlen=64)
        self._last_error: LineError | None = None
        self._error_t = 0.0            # when the last error line came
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
        # timing: the printer's queue, the link's round trip
        self.model = PlannerModel()
        self.motions: list[Motion] = []
        self._srtt: float | None = None
        self._rttvar = 0.0
        self._last_ok_t = 0.0
        self._resend_at = 0.0
        self._acked_sent = 0.0         # when the line acknowledged last was sent
        self._counter: int | None = None   # the firmware's line counter, when known for sure
        self._first_n = 1              # the lowest number this run streams with
        self._pre: deque[tuple[str, Motion]] = deque()   # the resume preamble, to send first
        self.board: Board | None = None

    # ================================================================== I/O
    def _write(self, text: str) -> None:
        data = text.encode("latin-1") + b"\n"
        try:
            self.port.write(data)
        except (SerialException, SerialTimeoutException, OSError) as e:
            raise PortLost(f"lost connection to the printer ({e})") from None
        self.stats.bytes_sent += len(data)
        self._quiet_since = self.clock()
        self._tx_free = max(self._quiet_since, self._tx_free) + len(data) * self._byte_time
        if self._halt_seen_at is not None:
            self.sent_after_halt += 1
        self.log.sent(text)

    def _read_some(self, deadline: float | None = None, ready_only: bool = False) -> None:
        # wake up in time for a near deadline (an ok due in a few ms), not READ_SLICE later
        near = deadline is not None and deadline - self.clock() < READ_SLICE
        want = FINE_SLICE if near else READ_SLICE
        try:
            if want != self._slice:
                self.port.timeout = self._slice = want
            waiting = self.port.in_waiting
            if ready_only and not waiting:
                return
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
                # a host that woke up late: what had arrived by then is not "too late"
                self._read_some(deadline, ready_only=True)
                if not self._lines:
                    return None
                break
            self._read_some(deadline)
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
        if isinstance(r, LineError):
            self._error_t = self._heard    # its Resend is on the way (_answering)
        if not isinstance(r, Start):
            self._alive = self._heard
            self._on_life(self._heard)
        if isinstance(r, Fatal):
            self._halt(r.text)
        temps = r.temps if isinstance(r, (Temps, Ok)) and r.temps else None
        if temps:
            self.temps.update(temps)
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
    def connect(self, boot_wait: float = 3.0, quiet: float = 0.25, attempts: int = 3) -> Board:
        """Wait for the (re)booting board, ask where its line counter is, then number from 1.

        Opening the port resets most boards (DTR): the bootloader eats input
        for a second or two, then Marlin prints "start" and a banner.  Wait
        for that to settle (or for silence, for boards that do not reset).
        Then, before renumbering anything, a probe above any number
        (COUNTER_PROBE) makes the board say its counter: a fresh board wants
        line 1, one that kept running wants the line after the last it took
        (``Board``; a resumed run needs it).  Then M110 N0 + probe + fence
        until the probe's "Resend: 1" proves the firmware counts from our
        line 1.  A silent port fails after ``attempts`` x 4.5 s at most.
        """
        t0 = self.clock()
        seen = False
        reset = False
        last = t0
        while True:
            now = self.clock()
            if now - t0 >= boot_wait or (seen and now - last >= quiet):
                break
            r = self._next(deadline=min(t0 + boot_wait, last + quiet) if seen else t0 + boot_wait)
            if r is not None and not isinstance(r, Noise):
                seen = True
                reset = reset or isinstance(r, Start)
                last = self.clock()
        self.log.event("handshake")
        t = min(self.timeout, 1.5)
        for _ in range(attempts):
            try:
                w = self._sync([], None, timeout=t, probe_n=COUNTER_PROBE)
                counter = w.resend - 1
                w = self._sync([frame(0, "M110 N0")], None, timeout=t)
            except PrinterReset:
                reset = True            # a slow boot: its banner came late; try again
                continue
            except NotResponding:
                continue
            if w.resend == 1:
                self.advanced = any(o[0] in ("n", "unnumbered") for o in w.oks)
                self.board = Board(reset=reset or counter == 0, last_line=counter)
                self._counter = 0
                self.log.event(f"ready (advanced ok: {self.advanced}; the board "
                               f"{'reset' if self.board.reset else 'did not reset'}, "
                               f"its counter was {counter})")
                return self.board
        raise NotResponding("the printer does not answer (wrong port or baud rate, "
                            "or the firmware is not Marlin?)")

    def query_temps(self) -> dict:
        """The heaters' state ({'T': (current, target), ...}; {} if no answer), right
        after connect: one numbered M105 (a board that is heating reports by itself)."""
        self._write(frame(1, POLL_FILL))
        self.max_sent = max(self.max_sent, 1)
        self._counter = None            # 0 or 1 now: stream() renumbers anyway
        patience = min(self.timeout, 3.0)
        start = self.clock()
        while True:
            # a board that ran on may still be busy with what it holds: wait while it
            # shows life (busy keepalives), as long as a sync would
            r = self._next(deadline=max(start, self._heard) + patience)
            if r is None or isinstance(r, (Resend, LineError)):
                return {}
            if isinstance(r, (Ok, Temps)) and r.temps:
                return dict(r.temps)

    def restore_counter(self) -> None:
        """Put the board's line counter back where connect() found it (a resume that was
        refused must leave the board as it was: its counter is how a later run knows what
        it took).  Best effort."""
        if self.board is not None and not self.board.reset:
            try:
                self._rebase(self.board.last_line)
            except LinkError:
                pass

    def _rebase(self, base: int) -> None:
        """Set the firmware's line counter to ``base`` (M110), proven by the probe's Resend.

        Safe: nothing is in flight, and M110 is exempt from the number check,
        so it is taken whatever the counter says."""
        for _ in range(3):
            try:
                w = self._sync([frame(0, f"M110 N{base}")], None, timeout=min(self.timeout, 1.5),
                               probe_n=max(self.max_sent, base) + 2)
            except NotResponding:
                continue
            if w.resend == base + 1:
                break
        else:
            raise NotResponding("the printer did not take M110 (renumbering for the resumed job)")
        self.log.event(f"renumbered: the next line is N{base + 1}")
        self._counter = base
        self._first_n = base + 1
        self.next_n = self.send_ptr = base + 1
        self.max_sent = self.wire_done = base

    # ============================================================== syncing
    def _sync(self, pre: list[str], expect: int | None, timeout: float,
              first_error: LineError | None = None, give_up: float | None = None,
              probe_n: int | None = None, backoff: float | None = None,
              settled_by_resend: bool = False) -> _Window:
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
        (default 3 x ``timeout``) without a single meaningful line.  ``probe_n``:
        the probe's number (default: above anything sent); ``backoff``: the first
        wait before sending a probe or fence again (default 0.25 s).

        ``settled_by_resend`` (a recovery, with ADVANCED_OK): a probe's Resend for
        the line after the last one sent ends the sync without a fence.  The
        firmware took every line, so nothing is re-sent or filled, and no answer
        still on its way can mislead: the oks of numbered lines carry their N,
        and the plain ok behind the Resend is the one ``_prev`` expects.  (When
        a line was refused the fence stays: a refused line whose N noise erased
        may be running unnumbered behind a full planner, and only the fence
        waits for its ok.)  It saves a round trip on every lost ok.
        """
        give_up = 3 * timeout if give_up is None else give_up
        for text in pre:
            self._write(text)
        w = _Window(resend=expect, first_error=first_error)
        mine: set[int] = set()
        probe_in = -1.0                # when the last probe's last byte reaches the firmware

        def send_probe():
            nonlocal probe_in
            self._write(probe_line(self.max_sent + 2 if probe_n is None else probe_n))
            probe_in = self._tx_free

        def send_fence():
            self._token += 1
            mine.add(self._token)
            self._write(fence_line(self._token))

        if expect is None:
            send_probe()
        else:
            send_fence()
        backoff = min(0.25 if backoff is None else backoff, timeout / 2)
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
                # (self._prev stays: the ok right behind a Resend or an echo can be later
                # than the back-off -- a busy host, a slow USB bridge -- and taken for a
                # command's it would make the host fill a line that never ran)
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
                if settled_by_resend and expect is None and r.n == self.max_sent + 1:
                    self._stale_fences |= mine
                    w.settled = True
                    return w
                if not mine:
                    if probe_in > self._error_t and self._byte_time:
                        # this Resend answers a refusal from before the probe, which
                        # reached the firmware after that drain: it will be refused in
                        # turn, and its drain would take a fence sent now with it (a
                        # back-off); the fence goes behind its Resend, or in a moment
                        next_try = min(next_try, self.clock() + self._answer_time())
                        probe_in = -1.0
                    else:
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
                prev = self._ok_owner(r)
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

    def _recover(self, reason: str, expect: int | None = None, count: bool = True,
                 backoff: float | None = None, early: bool = False) -> None:
        """Find out exactly where the firmware is, then continue from there.

        ``expect``: the line a Resend asked for.  After a Resend the firmware
        accepts nothing until it gets that number (every later line in flight
        has a higher one), so its position is known and final.
        """
        self.stats.recoveries += count and not early
        self.log.event(f"recovery ({reason}); in flight: {[l.n for l in self.inflight]}")
        try:
            # a 2 s floor: a loaded host machine must not end a job for a hiccup
            w = self._sync([], expect, timeout=self.timeout, give_up=max(3 * self.timeout, 2.0),
                           first_error=self._last_error if expect is not None else None,
                           backoff=backoff, settled_by_resend=self.advanced)
        except NotResponding:
            raise NotResponding(f"the printer stopped responding ({reason})") from None
        fw_last = w.resend - 1
        if fw_last > self.max_sent:
            raise LinkError(f"the printer expects line {w.resend} but only {self.max_sent} were sent "
                            "(was it reset, or is another program talking to it?)")
        if w.resend < self._first_n:
            raise LinkError(f"the printer asks for line N{w.resend}, before this run's first line "
                            f"N{self._first_n} (was it reset, or is another program talking to it?)")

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
        if early:
            if owed or fw_last < self.max_sent:
                self.stats.recoveries += 1          # an ok was lost, or a line was
                if w.settled:                       # (no fence waited for a late one)
                    self._maybe_late.append(frozenset(l.n for l in owed))
            else:
                self.stats.late += 1                # the ok was only late (a busy host)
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
        n = self.next_n
        motion = None
        if self._pre:                  # the resume preamble, numbered just below the job
            (text, motion), job, kind = self._pre.popleft(), None, "pre"
        elif self._job_ptr < len(self.job.commands):
            line_no = self._job_ptr + 1
            if slot_before(line_no) and n == wire_number(line_no) - 1:
                text, job, kind = POLL_FILL, None, "poll"
                self.stats.polls += 1
            else:
                if n != wire_number(line_no):
                    raise LinkError(f"internal error (line {line_no} would go out as N{n}, "
                                    f"not N{wire_number(line_no)})")
                text, job, kind = self.job.commands[self._job_ptr].text, self._job_ptr, "job"
                motion = self.motions[self._job_ptr]
                self._job_ptr += 1
        else:
            return None
        self.next_n += 1
        line = WireLine(n, text, job, kind, frame(n, text).encode("latin-1"), motion=motion)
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
            if self._drain_could_cut(line):
                return                 # wait for the answer to the line ahead
            self._write(line.framed.decode("latin-1"))
            line.t_sent = self.clock()
            line.tx_end = self._tx_free
            line.sends += 1
            self.stats.sent += 1
            self.inflight.append(line)
            self.inflight_bytes += size
            self.send_ptr += 1
            self.max_sent = max(self.max_sent, line.n)

    def _drain_could_cut(self, line: WireLine) -> bool:
        """Fast mode: whether ``line``, written now behind the last line in flight, could
        be cut right after its ``N<n> `` by the drain that follows a refusal of that line
        -- the one cut that leaves a command to run (docs/printer.md: case 2).

        The drain comes no sooner than DRAIN_AFTER byte times after the line ahead has
        arrived.  Written back to back (the wire still busy with it) the number is in
        by then; written late -- a host that read the last ok late -- it may not be."""
        if not self.inflight or not self._byte_time:
            return False
        ahead = self.inflight[-1]
        prefix = len(f"N{line.n} ") + 1
        number_in = max(self.clock(), self._tx_free) + prefix * self._byte_time
        return number_in >= ahead.tx_end + DRAIN_AFTER * self._byte_time

    def _ack(self, line: WireLine) -> None:
        try:
            self.inflight.remove(line)
            self.inflight_bytes -= len(line.framed) + 1
        except ValueError:
            pass
        if line.acked:
            return
        line.acked = True
        self._acked_sent = line.t_sent
        if line.kind == "job" and line.motion is not None and line.motion.move:
            self.model.acked(line.job, line.motion.seconds, self.clock(), since=line.t_sent)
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

    def _ok_owner(self, r: Ok):
        """What the line before this ok said it answers ("resend", "fence", ("unknown",
        text)), consumed; None: a command's ok.

        ADVANCED_OK's "ok N<n>" always answers line n: Marlin's own ok after a Resend,
        a fence echo or an unknown-command echo is a plain one, so that one was lost."""
        prev, self._prev = self._prev, None
        return None if r.n is not None else prev

    def _on_ok(self, r: Ok) -> None:
        prev = self._ok_owner(r)
        now = self.clock()
        last_ok, self._last_ok_t = self._last_ok_t, now
        if prev == "resend":
            self._await_clear = False  # clear to send the requested line
            return
        if prev == "fence":
            return
        if r.n is not None and (done := self.history.get(r.n)) is not None and done.acked:
            # the late ok of a line a recovery settled without a fence: stale (its
            # planner count too); it was counted as lost, so count it as late
            lines = next((s for s in self._maybe_late if r.n in s), None)
            if lines is not None:            # once per recovery, whichever of its lines
                self._maybe_late.remove(lines)
                self.stats.recoveries -= 1
                self.stats.late += 1
            return
        head = self.inflight[0] if self.inflight else None
        if isinstance(prev, tuple):    # after 'echo:Unknown command: "<text>"'
            if head is not None and head.text == prev[1]:
                self._ack(head)        # our own command, unknown to this firmware
            return                     # else: a fragment of a cut line; nothing ran
        if r.temps:
            polls = [l for l in self.inflight if l.text == POLL_FILL]
            if polls:                  # an M105's answer: it and every line before it ran
                for l in list(self.inflight):
                    self._ack(l)
                    if l is polls[0]:
                        break
            return
        if head is None:
            self.log.event("ok with nothing in flight (ignored)")
            return
        # the round trip, from the head's own ok when the printer had no reason to hold it
        # (Karn: a line sent once)
        t0 = max(head.t_sent, last_ok)
        expected = self._expected_ok(head, t0)
        if (head.sends == 1 and expected is not None and expected <= t0
                and (r.n is None or r.n == head.n)):
            self._sample(now - t0)
        if r.n is not None:
            for l in list(self.inflight):
                if l.n <= r.n:
                    self._ack(l)       # earlier ones ran before it: their oks were lost
        else:
            behind = len(self.inflight) > 1 and self._late_for(head, expected, now)
            self._ack(head)
            if behind:
                return self._one_behind()
        if r.advanced and r.planner_free is not None:   # ADVANCED_OK: the planner's exact fill
            self.model.occupancy(r.planner_free, now, since=self._acked_sent)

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
            self._resend_at = self.clock()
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

    def _answering(self) -> bool:
        """Whether the printer is in the middle of an answer: part of a line has come,
        or an error line whose Resend has not."""
        return bool(self._rx) or self._error_t == self._heard   # the last line heard

    def _answer_time(self) -> float:
        """Long enough for the rest of the longest answer (a refusal: ~60 bytes of
        error, then Resend and ok) to arrive."""
        return ANSWER_BYTES * self._byte_time + self._rto()

    def stream(self, job: Job, start: int = 0, preamble=(), state: State | None = None) -> Stats:
        """Send job.commands[start:]; returns when the firmware took all of them.

        ``preamble``: host lines sent first (a resume's re-heat and re-homing);
        ``state``: the job's state before line ``start`` if the caller knows it (the
        resume plan does): the timing then follows the job from there, not from line 1.
        Unless this continues where connect() left the numbering (a job from
        line 1), the firmware is renumbered first so that every job line gets
        its wire_number."""
        self.job = job
        self.start_index = start
        self._job_ptr = start
        self._job_done = [i < start for i in range(len(job.commands))]
        self.done_upto = start
        # the preamble's own timing: its heating and homing have none, but its M140,
        # G92, G90 ... answer at once, and a lost ok there must not cost the --timeout
        preamble = list(preamble)
        self._pre = deque(zip(preamble, motions(preamble)))
        if start >= len(job.commands) and not self._pre:
            return self.stats          # a board that ran on had every line already
        self.motions = motions((c.text for c in job.commands), start, state)
        first = start + 1
        base = wire_number(first) - 1 - slot_before(first) - len(self._pre)
        if base != self._counter:
            self._rebase(base)
        while True:
            self._fill_window()
            finished = (self._job_ptr >= len(job.commands) and not self._pre
                        and self.send_ptr >= self.next_n and not self.inflight and not self._await_clear)
            if finished:
                # Prove the firmware took the last line (a line can vanish silently
                # when noise merges it into its neighbour).
                self._recover("end of job", count=False)
                if self.send_ptr >= self.next_n:
                    return self.stats
                continue
            ceiling = self._quiet_since + self.timeout
            early = self._ok_deadline()
            r = self._next(deadline=ceiling if early is None else min(ceiling, early))
            if r is None and early is not None and self._answering():
                # not silence: a refusal (its error line, then Resend and ok) is longer
                # than an ok, and a probe sent into it would be drained with the fence
                # behind it (a 20 ms back-off); let the answer finish first
                r = self._next(deadline=min(ceiling, self.clock() + self._answer_time()))
            if r is None:
                overdue = early is not None and self.clock() < ceiling
                if overdue:
                    self.stats.early += 1
                else:
                    self.stats.timeouts += 1
                if self._await_clear and not self.inflight:
                    self._await_clear = False
                    if overdue:
                        # the ok behind the Resend is late or lost: a fence settles which
                        # (re-sending now could take that ok for the re-sent line's)
                        self._recover("the ok after a Resend is overdue", expect=self.send_ptr,
                                      early=True, backoff=min(0.25, max(0.02, 4 * self._rto())))
                    else:
                        self._prev = None       # the ok after Resend was lost
                    continue
                if not overdue:
                    self._prev = None           # a stale "what the next ok belongs to"
                # (overdue: keep it -- an echo's or a Resend's ok may be a hair behind it,
                # and the sync must not take it for a command that ran unnumbered)
                if overdue:
                    waited = self.clock() - self.inflight[0].t_sent
                    self._recover(f"no ok within {1000 * waited:.0f} ms: more than the printer's "
                                  "queue explains", backoff=min(0.25, max(0.02, 4 * self._rto())),
                                  early=True)
                else:
                    self._recover("no answer within the timeout")
                continue
            self._handle(r)

    def _late_for(self, head: WireLine, expected: float | None, now: float) -> bool:
        """Fast mode: could this ok be the *next* line's?  It came after that line's last
        byte could reach the printer, later than the head's needed.  After a lost ok every
        ok comes so, one line late: the host credits each to the line before, and its
        window of two runs one line short (ADVANCED_OK's numbers cannot be fooled so)."""
        if not self._byte_time or expected is None:
            return False
        ok_time = 3 * self._byte_time
        late = now >= max(self.inflight[1].tx_end, expected) + ok_time
        self._behind = self._behind + 1 if late else 0
        return self._behind >= self._behind_limit

    def _one_behind(self) -> None:
        self._behind = 0
        self.stats.early += 1
        lost = self.stats.recoveries
        self._recover("oks come one line late: one was lost", early=True,
                      backoff=min(0.25, max(0.02, 4 * self._rto())))
        # a false alarm (a host reading late) costs a probe: ask for more evidence next time
        self._behind_limit = 3 if self.stats.recoveries > lost else min(2 * self._behind_limit, 64)

    # ======================================================= lost-ok timing
    def _expected_ok(self, line: WireLine, t0: float) -> float | None:
        """When ``line``'s ok should come at the latest, the round trip aside (None: no
        estimate, e.g. heating or homing: only --timeout and the keepalives rule).

        ``t0``: when the firmware could start on it (sent, and the one before answered).
        A move waits for room in the planner; a command that waits for the planner
        to empty (G4, M400) for all of it."""
        m = line.motion
        if m is None:
            return t0
        if m.waits:
            if m.seconds is None:
                return None
            return self.model.drained_at(t0) + m.seconds * self.model.scale
        if m.move:
            return self.model.room_at(t0)
        return t0

    def _on_life(self, now: float) -> None:
        """Track the printer's own reports while the head is a wait of unknown length.

        During M109/M190 Marlin reports temperatures every second, and any blocking
        command sends busy keepalives: their rhythm is the only clock such a wait has.
        When they stop, the wait ended; if no ok came, it was lost.  The rhythm is
        measured from the line's (last) sending: the wait starts when it arrives."""
        head = self.inflight[0] if self.inflight else None
        if head is None or self._expected_ok(head, head.t_sent) is not None:
            self._waiting = None
            return
        _, sent, last, gap = self._wait_of(head) or (head, head.t_sent, head.t_sent, 0.0)
        self._waiting = (head, sent, now, max(gap, now - last))

    def _wait_of(self, head: WireLine) -> tuple | None:
        w = self._waiting
        return w if w is not None and w[0] is head and w[1] == head.t_sent else None

    def _reports_deadline(self, head: WireLine) -> float | None:
        """When a wait of unknown length has been silent for longer than twice the longest
        silence between its reports (None: it has shown no rhythm yet)."""
        w = self._wait_of(head)
        if w is None or not w[3]:
            return None
        _, _, last, gap = w
        return last + 2 * gap + self._rto()

    def _ok_deadline(self) -> float | None:
        if self.inflight:
            head = self.inflight[0]
            expected = self._expected_ok(head, max(head.t_sent, self._last_ok_t))
            if expected is None:
                return self._reports_deadline(head)
            return expected + self._rto()
        if self._await_clear:
            return self._resend_at + self._rto()   # the ok right behind a Resend
        return None

    def _sample(self, rtt: float) -> None:
        """One round trip of a line the printer answered at once (RFC 6298's estimator)."""
        if self._srtt is None:
            self._srtt, self._rttvar = rtt, rtt / 2
        else:
            self._rttvar = 0.75 * self._rttvar + 0.25 * abs(self._srtt - rtt)
            self._srtt = 0.875 * self._srtt + 0.125 * rtt

    def _rto(self) -> float:
        """How long past its expected time an ok may be late before it counts as lost.
        (A loaded host's own late wake-ups do not count: _next reads what had arrived
        before it gives up.)"""
        if self._srtt is None:
            return min(0.25, self.timeout)
        return min(max(self._srtt + 4 * self._rttvar, RTO_MIN), self.timeout)

    # ============================================================= shutdown
    def shutdown(self, wait: float = 3.0) -> bool:
        """Heaters, fan and motors off (after Ctrl-C).  Best effort; True if the printer
        confirmed the heaters off.

        Sent unnumbered: Marlin accepts them whatever its line counter says,
        and they are idempotent, so sending them twice is harmless.  M108 first:
        a firmware with EMERGENCY_PARSER acts on it on arrival and ends a heating
        wait (M109/M190), during which it reads nothing else; without it the
        commands wait until the heating is done.  The fences behind them prove
        they ran: an echo comes only once everything before it has run.
        """
        heat, rest = ["M108", "M104 S0", "M140 S0"], ["M107", "M84"]
        heated: set[int] = set()
        done: set[int] = set()
        confirmed = False
        for _ in range(2):
            for c in heat:
                self._write(c)
            self._token += 1
            heated.add(self._token)
            self._write(fence_line(self._token))
            for c in rest:
                self._write(c)
            self._token += 1
            done.add(self._token)
            self._write(fence_line(self._token))
            end = self.clock() + wait / 2
            while self.clock() < end:
                try:
                    r = self._next(deadline=end)
                except PrinterHalted:
                    return False
                tok = fence_token(r.command) if isinstance(r, Unknown) else None
                if tok in heated:
                    confirmed = True
                    self.log.event("heaters off: confirmed")
                elif tok in done:
                    self.log.event("heaters, fan and motors off: confirmed")
                    return True
            if confirmed:
                return True
        return False

    def busy_with(self) -> str | None:
        """The command the printer is still busy with (the oldest line in flight)."""
        return self.inflight[0].text if self.inflight else None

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

    def resume_point(self, planner_lost: bool = True) -> int:
        """The command line (1-based) a resumed job must start with.

        The line after the last one confirmed, or earlier if ``planner_lost``:
        a board that resets loses the acknowledged moves that had not run yet
        (its planner's contents, at most PlannerModel.capacity moves), and
        with them everything after the first of them.  Judged as of the
        firmware's last answer -- no later than the sending of the line it
        answered last, since the host may have read it late -- a reset comes
        after that."""
        first = self.done_upto
        if planner_lost:
            first = min([first] + self.model.pending(min(self._alive, self._acked_sent)))
        return max(first, self.start_index) + 1
