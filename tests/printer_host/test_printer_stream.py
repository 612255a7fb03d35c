"""End-to-end streaming to the simulated Marlin: exactly once, in order, under faults."""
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
