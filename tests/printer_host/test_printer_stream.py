"""End-to-end streaming to the simulated Marlin: exactly once, in order, under faults."""
import math
import re
import time

import pytest

from printer.link import Link, Listener
from support.sim import executed_texts, firmware, fresh_name, job_texts, sim_url, slow_moves, stream


class Temps(Listener):
    def __init__(self):
        self.reports = []

    def on_temps(self, temps):
        self.reports.append(temps)


@pytest.mark.parametrize("fast", [False, True], ids=["safe", "fast"])
def test_clean_job_runs_every_line_once_in_order(job3000, fast):
    name = fresh_name()
    seen = Temps()
    # Nothing is lost on a clean link, so a generous timeout costs nothing and
    # keeps a loaded machine's scheduling pauses from passing for lost oks.
    link, stats = stream(sim_url(name), job3000, fast=fast, listener=seen, timeout=2.0)
    fw = firmware(name)
    assert executed_texts(fw) == job_texts(job3000)
    # every job line ran numbered, numbers strictly increasing
    ns = [e.n for e in fw.executed if e.known and not e.text.startswith("M110")]
    assert None not in ns and ns == sorted(ns)
    assert stats.resends == 0 and stats.recoveries == 0
    # M109/M190 wait reports and M105 polls were parsed
    assert any(t["T"][1] == 210 and t["T"][0] > 200 for t in seen.reports)
    assert any(t["B"][1] == 60 for t in seen.reports)
    assert fw.stats["rx_overflow"] == 0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_safe_mode_exactly_once_under_noise(job1500, seed):
    name = fresh_name()
    url = sim_url(name, seed=seed, corrupt=0.01, drop_ok=0.005, noise=0.005)
    link, stats = stream(url, job1500, fast=False)
    fw = firmware(name)
    assert executed_texts(fw) == job_texts(job1500)
    assert not [e for e in fw.executed if e.n is None and e.known and e.text != "M105"]
    assert fw.stats["line_errors"] > 0 and stats.resends > 0    # faults did happen
    assert stats.anomalies == []


def test_safe_mode_exactly_once_newer_marlin_and_byte_rate(job1500):
    # dup_tolerant: 2.1.x builds that drop a repeat of the last two numbers silently
    name = fresh_name()
    url = sim_url(name, seed=5, corrupt=0.01, drop_ok=0.005, dup_tolerant=1, baud=2000000)
    lines = job1500[:900]
    link, stats = stream(url, lines, fast=False)
    assert executed_texts(firmware(name)) == job_texts(lines)


@pytest.mark.parametrize("seed,adv", [(1, 1), (2, 0)])
def test_fast_mode_under_noise_avr_timing(job1500, seed, adv):
    """AVR Marlin prints the Error line before draining RX; with two lines in flight
    the line behind a refused one is then drained whole, so nothing runs twice."""
    name = fresh_name()
    url = sim_url(name, seed=seed, corrupt=0.01, drop_ok=0.005, noise=0.005, advanced_ok=adv,
                  baud=1000000)
    link, stats = stream(url, job1500, fast=True)
    got, want = executed_texts(firmware(name)), job_texts(job1500)
    assert sorted(got) == sorted(want)
    if not stats.anomalies:
        assert got == want
    assert stats.resends > 0 and link.advanced == bool(adv)


def test_fast_mode_detects_cut_lines_usb_timing(job1500):
    """Boards that drain at once (txblock=0) cut the line behind a refused one; when
    its tail runs the link must say so (docs/printer.md: fast mode's limits)."""
    name = fresh_name()
    url = sim_url(name, seed=21, corrupt=0.01, advanced_ok=1, baud=1000000, txblock=0)
    link, stats = stream(url, job1500, fast=True)
    got, want = executed_texts(firmware(name)), job_texts(job1500)
    if got != want:
        assert stats.anomalies and all("line " in a for a in stats.anomalies)


class _FlipFirstN:
    """Port proxy: on the k-th job line, turn its leading 'N' into 'n' (one bit flip).

    Marlin 2.1's parser is case-insensitive, but its line-number check is not:
    the line runs as an unnumbered command and answers a plain ok.
    """

    def __init__(self, port, k):
        self.port, self.k, self.seen = port, k, 0

    def write(self, data):
        if data.startswith(b"N") and b" G1 " in data:
            self.seen += 1
            if self.seen == self.k:
                data = b"n" + data[1:]
        return self.port.write(data)

    def __getattr__(self, name):
        return getattr(self.port, name)

    def __setattr__(self, name, value):
        if name in ("port", "k", "seen"):
            object.__setattr__(self, name, value)
        else:
            setattr(self.port, name, value)


def _stream_flipped(lines, fast, k=300):
    import serial
    from printer.gcode import parse_job
    name = fresh_name()
    port = _FlipFirstN(serial.serial_for_url(sim_url(name)), k)
    try:
        link = Link(port, fast=fast, timeout=0.2)
        link.connect(boot_wait=1.0, quiet=0.05)
        stats = link.stream(parse_job(lines))
    finally:
        port.close()
    fw = firmware(name)
    assert [e for e in fw.executed if e.n is None and e.text.startswith("G1")]  # it did run unnumbered
    return fw, stats


def test_line_run_unnumbered_is_not_run_again(job1500):
    fw, stats = _stream_flipped(job1500, fast=False)
    assert executed_texts(fw) == job_texts(job1500)
    assert stats.fills == 1


def test_fast_mode_line_run_unnumbered_is_detected(job1500):
    """In fast mode the late ok of a line run unnumbered can look like the tail of the
    next line cut by a drain; the link then re-sends and says so (docs/printer.md)."""
    fw, stats = _stream_flipped(job1500, fast=True)
    got, want = executed_texts(fw), job_texts(job1500)
    if got != want:
        assert [a for a in stats.anomalies if "may run twice" in a]
        dup = [i for i in range(1, len(got)) if got[i] == got[i - 1]]
        assert len(dup) == 1 and got[:dup[0]] + got[dup[0] + 1:] == want   # a back-to-back repeat


def test_resume_numbering_starts_at_requested_line(job1500):
    name = fresh_name()
    start = 700
    link, _ = stream(sim_url(name), job1500, start=start - 1)
    assert executed_texts(firmware(name)) == job_texts(job1500)[start - 1:]
    assert link.last_done_line() == len(job_texts(job1500))


@pytest.mark.parametrize("fast", [False, True], ids=["safe", "fast"])
def test_a_lost_ok_costs_milliseconds_not_the_timeout(job1500, fast):
    """Each lost ok used to cost the whole --timeout; now the host probes as soon as the
    printer's silence is more than its queue explains."""
    name = fresh_name()
    t0 = time.monotonic()
    link, stats = stream(sim_url(name, seed=8, drop_ok=0.01), job1500, fast=fast, timeout=2.0)
    took = time.monotonic() - t0
    fw = firmware(name)
    lost = fw.stats["oks_dropped"]
    assert executed_texts(fw) == job_texts(job1500)
    assert lost >= 8 and stats.timeouts == 0
    if not fast:    # fast mode: the next ok often covers a lost one (the window runs a line short)
        assert stats.early >= lost // 2
    assert took < 4.0, f"{lost} lost oks took {took:.1f} s (a timeout each would be {2 * lost} s)"


def test_early_probes_with_a_full_planner_run_nothing_twice():
    """Printer-bound: each ok waits for a move to end.  The deadline follows the moves the
    planner holds; a probe that comes early anyway is refused by number, so nothing runs twice."""
    lines = slow_moves(300)
    name = fresh_name()
    link, stats = stream(sim_url(name, seed=3, drop_ok=0.02), lines, timeout=2.0)
    fw = firmware(name)
    assert executed_texts(fw) == job_texts(lines)
    ns = [e.n for e in fw.executed if e.known and not e.text.startswith("M110")]
    assert None not in ns and ns == sorted(set(ns))
    assert fw.stats["oks_dropped"] >= 2 and stats.early >= 1 and stats.timeouts == 0
    # the planner is full: most oks wait for a move; the host does not take that for a loss
    assert stats.late <= 0.05 * len(lines), stats


class _LateOk:
    """Port proxy for the printer's answers: the first ``count`` oks right after a
    trigger reach the host ``delay`` s late (a slow USB bridge, a busy host), or only
    when the host writes its next line (``delay=math.inf``: past any deadline, yet just
    before the printer's answer to that line), or never (``delay=None``); every line
    behind a late one waits for it (in order).  The trigger is a line received that
    starts with ``after``, or a line the host wrote that contains ``after_sent`` (the
    ok that answers it, in safe mode); only once the host wrote a line containing
    ``armed_by`` (if given: the handshake's Resends and fences look alike).  The ok
    after ``after_sent`` is the next one that starts with ``ok_sent`` (with ADVANCED_OK:
    ``b"ok N<n> "``, the line's own, not a late fence's).  Job lines numbered in
    ``spoil`` ({n: (index, byte)}) get a byte changed on the way out."""

    def __init__(self, port, *, after=None, after_sent=None, ok_sent=b"ok", armed_by=None,
                 delay=0.3, count=1, spoil=()):
        self.port, self.after, self.after_sent, self.ok_sent = port, after, after_sent, ok_sent
        self.armed_by, self.armed = armed_by, armed_by is None
        self.delay, self.count, self.spoil = delay, count, dict(spoil)
        self.raw = b""
        self.queue: list[tuple[bytes, float]] = []   # (line, when it may be read)
        self.hold = None                             # the next ok starting so is the one

    def write(self, data):
        self._pull()
        self.queue = [(line, 0.0 if due == math.inf else due) for line, due in self.queue]
        m = re.match(rb"N(\d+) ", data)
        if m and int(m.group(1)) in self.spoil:
            at, byte = self.spoil.pop(int(m.group(1)))
            data = data[:at] + byte + data[at + 1:]
        self.armed = self.armed or self.armed_by in data
        if self.armed and self.count and self.hold is None and self.after_sent is not None \
                and self.after_sent in data:
            self.hold = self.ok_sent
        return self.port.write(data)

    def _pull(self):
        if self.port.in_waiting:
            self.raw += self.port.read(self.port.in_waiting)
        while b"\n" in self.raw:
            line, self.raw = self.raw.split(b"\n", 1)
            self._take(line)

    def _take(self, line: bytes) -> None:
        """Queue one of the printer's lines (newline stripped), or hold it."""
        if self.hold and line.startswith(self.hold):
            self.hold, self.count = None, self.count - 1
            if self.delay is not None:               # (else lost)
                self.queue.append((line + b"\n", time.monotonic() + self.delay))
            return
        if self.armed and self.count and self.hold is None and self.after is not None \
                and line.startswith(self.after):
            self.hold = b"ok"
        self.queue.append((line + b"\n", 0.0))

    def _ready(self) -> int:
        """How many queued lines may be read now (in order: a late line holds back the rest)."""
        now = time.monotonic()
        return next((i for i, (_, due) in enumerate(self.queue) if due > now), len(self.queue))

    @property
    def in_waiting(self):
        self._pull()
        return sum(len(line) for line, _ in self.queue[:self._ready()])

    def read(self, size=1):
        end = time.monotonic() + (self.port.timeout or 0)
        while True:
            self._pull()
            k = self._ready()
            if k or time.monotonic() >= end:
                break
            time.sleep(0.0005)
        out = b""
        while k and (not out or len(out) + len(self.queue[0][0]) <= size):   # whole lines
            out += self.queue.pop(0)[0]
            k -= 1
        return out

    def __getattr__(self, name):
        return getattr(self.port, name)


class _OkBehindResend(_LateOk):
    """The ok of the line the host wrote with ``after_sent`` comes after the probe's
    Resend and the ok behind it: Marlin refuses a probe as it reads it, while the
    line before it may still wait in its command ring for room in the planner (its
    ok comes once it runs)."""

    def __init__(self, port, **kw):
        super().__init__(port, delay=None, **kw)
        self.held, self.resent = None, False

    def _take(self, line: bytes) -> None:
        if self.hold and line.startswith(self.hold):
            self.hold, self.count, self.held = None, self.count - 1, line + b"\n"
            return
        self.queue.append((line + b"\n", 0.0))
        if self.held is not None:
            if line.startswith(b"Resend:"):
                self.resent = True
            elif self.resent and line.strip() == b"ok":
                self.queue.append((self.held, 0.0))
                self.held = None


class _SlowResend(_LateOk):
    """The first ``count`` Resends come ``delay`` s after the error line before them
    (and every line behind them waits): a refusal's answer is longer than an ok."""

    def _take(self, line: bytes) -> None:
        if self.armed and self.count and line.startswith(b"Resend:"):
            self.count -= 1
            self.queue.append((line + b"\n", time.monotonic() + self.delay))
            return
        self.queue.append((line + b"\n", 0.0))


def _stream_late(lines, *, start=0, preamble=(), timeout=2.0, sim=None, proxy=None, **late):
    import serial
    from printer.gcode import parse_job
    name = fresh_name()
    port = (proxy or _LateOk)(serial.serial_for_url(sim_url(name, **(sim or {}))), **late)
    try:
        link = Link(port, timeout=timeout)
        link.connect(boot_wait=0.3, quiet=0.05)
        stats = link.stream(parse_job(lines), start, preamble)
    finally:
        port.close()
    return firmware(name), stats


def test_an_echo_whose_ok_is_late_is_not_a_command_that_ran(job1500):
    """Noise turns a line's N into J: Marlin echoes 'Unknown command: "J.."', then ok.
    If that ok is later than the host's deadline and the recovery's first back-off,
    the sync must still pair it with the echo (it used to count it as a command run
    unnumbered and fill the line, which never ran: a gap)."""
    lines = job1500[:120]
    fw, stats = _stream_late(lines, after=b'echo:Unknown command: "J', spoil={60: (0, b"J")})
    assert executed_texts(fw) == job_texts(lines) and stats.fills == 0


def test_a_resend_whose_ok_is_late(job1500):
    """A refused line's Resend is followed by ok; if that ok is late, the line is not
    re-sent blind: the late ok would be taken for the re-sent line's, the host would run
    one line ahead -- two lines at the printer in safe mode -- and the next refusal would
    drain the line sent behind the refused one (or cut it: its tail could run).  The ok
    comes when the host writes again: after its deadline, before the re-sent line's.
    (Bytes take their time on the wire, so a line sent too early reaches the drain.)"""
    lines = job1500[:120]
    fw, stats = _stream_late(lines, after=b"Resend:", armed_by=b"N60 ", delay=math.inf,
                             sim={"baud": 250000}, spoil={60: (-2, b"?"), 63: (-2, b"?")})
    assert executed_texts(fw) == job_texts(lines) and stats.fills == 0
    assert fw.stats["line_errors"] >= 2
    # no job line was ever behind a refused one (a probe re-sent by a recovery's back-off
    # may be: it is harmless by design)
    assert not [d for d in fw.drained if re.search(rb"N\d+ [GM]", d)], fw.drained


def test_a_lost_ok_in_the_resume_preamble_costs_milliseconds(job1500):
    """A resume after a reset sends its preamble first (M140, M104, G92 ...).  Those
    answer at once; a lost ok there used to cost the whole --timeout (the preamble had
    no timing at all, as if every line were a heating wait)."""
    lines = job1500[:200]
    preamble = ["M140 S60", "M104 S210", "G92 E0", "G90"]
    t0 = time.monotonic()
    fw, stats = _stream_late(lines, start=150, preamble=preamble, timeout=3.0,
                             after_sent=b"M104 S210", delay=None)
    assert time.monotonic() - t0 < 2.5 and stats.timeouts == 0 and stats.early >= 1
    assert executed_texts(fw) == preamble + job_texts(lines)[150:]


def test_a_refusal_heard_is_waited_for_not_probed(job1500, monkeypatch):
    """A refused line's answer -- 40 to 60 bytes of error, then Resend and ok -- is
    longer than an ok, so its Resend can come after the deadline of the line's ok.
    An error heard means its Resend is on the way: the host waits for it and re-sends
    the line, with no recovery.  (It used to probe: the probe reached the firmware
    behind the refusal's drain, was refused in turn and drained the fence sent behind
    it, a 20 ms back-off on about one refused line in four at 250000 baud.)  A 50 ms
    allowance floor, and the Resend 80 ms behind its error, past it."""
    import printer.link
    monkeypatch.setattr(printer.link, "RTO_MIN", 0.05)
    lines = job1500[:120]
    fw, stats = _stream_late(lines, proxy=_SlowResend, armed_by=b"N60 ", delay=0.08,
                             sim={"baud": 250000}, spoil={60: (-2, b"?")})
    assert executed_texts(fw) == job_texts(lines)
    assert stats.resends == 1 and (stats.early, stats.recoveries, stats.fills) == (0, 0, 0), stats


def test_advanced_ok_a_lost_ok_needs_no_fence(job1500, monkeypatch):
    """ADVANCED_OK: a lost ok's probe answers "Resend: <the line after the last sent>":
    the firmware took every line, nothing is re-sent, and any late ok names its line,
    so the recovery ends there, without a fence's round trip.  (A 50 ms allowance
    floor, as below: this host's hiccups must not add recoveries of their own.)"""
    import printer.link
    monkeypatch.setattr(printer.link, "RTO_MIN", 0.05)

    def fences(fw):
        return [e.text for e in fw.executed if e.text.startswith("M8888")]

    lines = job1500[:120]
    clean, _ = _stream_late(lines, sim={"advanced_ok": 1}, count=0)
    fw, stats = _stream_late(lines, sim={"advanced_ok": 1}, after_sent=b"N60 ",
                             ok_sent=b"ok N60 ", delay=None)
    assert executed_texts(fw) == job_texts(lines)
    assert stats.recoveries == 1 and stats.fills == 0
    assert len(fences(fw)) == len(fences(clean)) > 0      # the handshake's and the job end's


def test_advanced_ok_a_late_ok_behind_the_probes_resend_counts_late(job1500, monkeypatch):
    """ADVANCED_OK: the probe's Resend settles the recovery, and the line's own ok
    comes after it: stale (the line is done), and it was only late, not lost.  (A
    50 ms allowance floor keeps this host's own hiccups from adding early probes.)"""
    import printer.link
    monkeypatch.setattr(printer.link, "RTO_MIN", 0.05)
    lines = job1500[:120]
    fw, stats = _stream_late(lines, sim={"advanced_ok": 1}, proxy=_OkBehindResend,
                             after_sent=b"N60 ", ok_sent=b"ok N60 ")
    assert executed_texts(fw) == job_texts(lines)
    assert (stats.early, stats.late, stats.recoveries, stats.fills) == (1, 1, 0, 0), stats


def test_advanced_ok_names_its_line_when_the_resends_ok_is_lost(job1500, monkeypatch):
    """ADVANCED_OK: the recovery of a lost ok ends at the probe's Resend; the plain ok
    behind that Resend is lost too.  The next "ok N.." names its line: it must not be
    taken for the Resend's (the host would then miss that line's ok and probe again).
    (A 50 ms allowance floor: on a loaded machine this host's own hiccups added early
    probes, and one near line 60 made a second recovery of its own.)"""
    import printer.link
    monkeypatch.setattr(printer.link, "RTO_MIN", 0.05)
    lines = job1500[:120]
    fw, stats = _stream_late(lines, sim={"advanced_ok": 1}, after_sent=b"N60 ",
                             ok_sent=b"ok N60 ", count=2, armed_by=b"N60 ",
                             after=b"Resend: ", delay=None)
    assert executed_texts(fw) == job_texts(lines)
    assert stats.recoveries == 1, stats


@pytest.mark.parametrize("wait", [b"M190", b"M109"])
def test_a_lost_ok_after_a_heating_wait_costs_seconds_of_reports_not_the_timeout(job1500, wait):
    """M109/M190 take as long as the heaters need: the G-code says nothing of it.  But
    while they wait Marlin reports temperatures every second; once those stop the wait
    is over, and an ok that has not come by then was lost (it used to cost --timeout)."""
    lines = job1500[:60]
    t0 = time.monotonic()
    fw, stats = _stream_late(lines, timeout=3.0, after_sent=wait, delay=None)
    assert executed_texts(fw) == job_texts(lines)
    assert stats.timeouts == 0 and stats.early >= 1 and time.monotonic() - t0 < 2.5


class _Wire:
    """A port that only records what the host writes (baud rate known, no answers)."""
    baudrate, timeout, in_waiting = 250000, 0.02, 0

    def __init__(self):
        self.sent = []

    def write(self, data):
        self.sent.append(data)
        return len(data)

    def read(self, size=1):
        return b""


def test_fast_mode_does_not_send_a_line_late_behind_one_that_may_be_refused(job1500):
    """Fast mode keeps two lines in flight.  If the line ahead is refused, Marlin drains
    what has arrived behind it once its Error line is out; a line written right behind
    has its "N<n> " in by then.  One written late (the host read the last ok late: a
    loaded machine, a slow USB bridge) may be cut just after it, and its command runs
    unnumbered, out of order (the soak caught it).  Then the host waits for the answer."""
    from printer.gcode import parse_job
    from printer.motion import motions
    t = [100.0]
    port = _Wire()
    link = Link(port, fast=True, clock=lambda: t[0])
    link.job = parse_job(job1500)
    link.motions = motions(c.text for c in link.job.commands)
    link._job_done = [False] * len(link.job.commands)
    link._fill_window()                       # N1 (the poll) and N2, back to back
    assert len(port.sent) == 2
    link._ack(link.inflight[0])               # N1's ok, read while N2 is still on the wire
    link._fill_window()
    assert len(port.sent) == 3                # N3 right behind N2
    t[0] = link.inflight[-1].tx_end + 0.002   # N2's ok read late: N3's last byte is long in
    link._ack(link.inflight[0])
    link._fill_window()
    assert len(port.sent) == 3                # N4 waits for N3's answer
    link._ack(link.inflight[0])
    link._fill_window()
    assert len(port.sent) == 5                # then two in flight again
