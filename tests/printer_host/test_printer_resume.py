"""Resuming exactly once (issue 14): after a drop with the board still running, a drop
that resets the board, a reset with the port open, and a Ctrl-C.  Each time the run
stops, the advised --resume-from-line is run against the same simulated board, and its
log -- what it executed, minus what a reset undid -- must be the job, each line once."""
import re

import pytest

import printer.host as host
from printer import JobError, JobFailed, StreamInterrupted, StreamOptions, stream
from printer.progress import Progress
from printer.sample import synthetic_job
from support.sim import HOST_LINES, firmware, fresh_name, job_log, job_texts, sim_url, slow_moves

SHUTDOWN = ["M104 S0", "M140 S0", "M107", "M84"]        # after M108 (a host line, like M105)


@pytest.fixture(autouse=True)
def quick_boot(monkeypatch):
    # a board that did not reset says nothing on connect; the host waits BOOT_WAIT for a banner
    monkeypatch.setattr(host, "BOOT_WAIT", 0.3, raising=False)


@pytest.fixture(scope="module")
def job():
    return synthetic_job(moves=400, layers=4, seed=3)


def _fail(lines, url, **opts):
    with pytest.raises(JobFailed) as e:
        stream(lines, url, StreamOptions(timeout=2.0, **opts), progress=False)
    return e.value


def _acked(e):
    return int(re.search(r"last acknowledged line: (\d+) of", str(e)).group(1))


def _resume(lines, name, line, **opts):
    # the same name reaches the same board again (its own settings; the URL's are ignored)
    return stream(lines, sim_url(name), StreamOptions(resume_from_line=line, timeout=2.0, **opts),
                  progress=False)


def _ran(fw, session):
    return sum(1 for x in fw.executed if x.session == session and x.known
               and x.text not in HOST_LINES and not x.text.startswith("M110"))


def test_wire_numbers_name_the_command_line():
    from printer.link import POLL_EVERY, last_command, slot_before, wire_number
    assert (wire_number(1), wire_number(2)) == (2, 3)          # N0 M110, N1 the poll
    for line in range(1, 3 * POLL_EVERY + 3):
        n = wire_number(line)
        assert last_command(n) == line and last_command(n - 1) == line - 1
        if slot_before(line):
            assert line == 1 or wire_number(line - 1) == n - 2    # a poll number in between
    assert [l for l in range(1, 1000) if slot_before(l)] == [1, POLL_EVERY + 1, 2 * POLL_EVERY + 1, 3 * POLL_EVERY + 1]


@pytest.mark.parametrize("fast", [False, True], ids=["safe", "fast"])
def test_drop_with_the_board_running(job, fast, capsys):
    """The port vanishes with the in-flight line's ok, the board runs on: the line ran.
    Today's advice (last acknowledged + 1) would run it twice; the board's own line
    counter says what it took, and the resumed run continues right after it."""
    name = fresh_name()
    e = _fail(job, sim_url(name, drop_after=150), fast=fast)
    fw = firmware(name)
    assert e.reason.startswith("lost connection to the printer")
    report = stream(job, sim_url(name), StreamOptions(resume_from_line=e.resume_from_line, timeout=2.0,
                                                      fast=fast))
    assert job_log(fw) == job_texts(job)                     # every line once, in order
    took = _ran(fw, 0)                                       # what the board ran of the first run
    assert took > _acked(e) >= e.resume_from_line - 1       # the line in flight had run
    assert e.board_reset is None
    assert "if it did not reset it continues after the last line the printer took" in str(e)
    assert report.board_reset is False and report.preamble == ()
    assert report.resumed_from == took + 1 and report.skipped == took + 1 - e.resume_from_line
    err = capsys.readouterr().err
    assert f"qr3d: resuming at line {took + 1} of {len(job_texts(job))} (file line " in err
    assert "the printer did not reset (it had taken lines up to" in err


def test_resumed_run_says_the_board_did_not_reset(job, capsys):
    name = fresh_name()
    e = _fail(job, sim_url(name, drop_after=100))
    stream(job, sim_url(name), StreamOptions(resume_from_line=e.resume_from_line, timeout=2.0))
    stream(job, sim_url(fresh_name()), StreamOptions(resume_from_line=9, timeout=2.0))  # a fresh board
    err = capsys.readouterr().err
    assert "the printer did not reset (it had taken lines up to" in err
    assert "the printer has reset (its planner, position and heaters were lost)" in err


@pytest.mark.parametrize("fault,lines", [
    (dict(drop_after=150, drop_reset=1, advanced_ok=1), "job"),     # ADVANCED_OK: P says what it holds
    # a full planner: 15 moves (20 ms each, so a busy test machine's host keeps it full)
    (dict(drop_after=80, drop_reset=1, speed=100), "slow"),
    (dict(reset_after=150, advanced_ok=1), "job"),                  # the port stays: "start" mid-job
    (dict(reset_after=80, speed=100), "slow"),
], ids=["drop-reset-adv", "drop-reset-full", "reset-adv", "reset-full"])
def test_reset_loses_the_planner_and_the_resume_replays_exactly_that(job, fault, lines):
    """Marlin acknowledges a move when it is planned; a reset loses the planner.  The
    advice starts at the first line that may not have run, and with ADVANCED_OK (its
    P field) or a full planner (15 moves) the host knows that line exactly."""
    lines = job if lines == "job" else slow_moves(120)
    name = fresh_name()
    e = _fail(lines, sim_url(name, **fault))
    fw = firmware(name)
    assert fw.resets == 1 and [x for x in fw.lost if x.text.startswith("G1")]
    if "reset_after" in fault:
        assert e.board_reset is True and e.reason.startswith("the printer restarted")
    assert e.resume_from_line == len(job_log(fw)) + 1 <= _acked(e)   # before the last acknowledged
    if lines is not job:                                     # up to 15 (a slow host may leave a gap)
        lost = [x for x in fw.lost if x.known]               # a fence the host sent is not a job line
        assert 10 <= len(lost) <= 15 and e.resume_from_line == _acked(e) + 1 - len(lost)
    report = _resume(lines, name, e.resume_from_line, z_unmoved=True)
    assert report.board_reset is True and report.resumed_from == e.resume_from_line
    assert "G28 X Y" in report.preamble and "G28" not in report.preamble   # Z is not homed
    assert job_log(fw, {1: report.preamble}) == job_texts(lines)


def test_preamble_restores_what_the_job_set(job):
    name = fresh_name()
    e = _fail(job, sim_url(name, reset_after=300, advanced_ok=1))
    report = _resume(job, name, e.resume_from_line, z_unmoved=True)
    pre = report.preamble
    assert pre[:2] == ("M140 S60", "M104 S210") and pre.index("M190 S60") < pre.index("M109 S210")
    z = re.fullmatch(r"G92 Z([\d.]+)", pre[2]).group(1)
    assert pre[3:6] == ("G91", "G1 Z2 F600", "G90")            # off the part before it heats, homes
    assert pre.index("G28 X Y") > pre.index("M109 S210")
    assert re.fullmatch(r"G0 X[\d.]+ Y[\d.]+ F3000", pre[pre.index("G28 X Y") + 1])
    assert f"G1 Z{z} F600" in pre
    assert pre[-4:-2] == ("G90", "M82") and pre[-2].startswith("G92 E") and pre[-1].startswith("G1 F")


def test_resume_after_a_reset_refuses_without_z_confirmation(job):
    name = fresh_name()
    e = _fail(job, sim_url(name, reset_after=150, advanced_ok=1))
    fw = firmware(name)
    before = len(job_log(fw))
    with pytest.raises(JobError) as r:
        _resume(job, name, e.resume_from_line)
    msg = str(r.value)
    assert msg.startswith(f"--resume-from-line {e.resume_from_line}: the printer has reset")
    assert "homing Z could drive the nozzle into it" in msg and "z_unmoved=True" in msg
    assert len(job_log(fw)) == before                        # nothing of the job was sent


def test_resume_before_anything_is_printed_homes_every_axis(job):
    """No part on the bed yet (line 9 is the first layer's Z move): a full G28 is safe."""
    name = fresh_name()
    report = _resume(job, name, 9)
    assert report.board_reset is True and "G28" in report.preamble and "G28 X Y" not in report.preamble
    assert job_log(firmware(name), {0: report.preamble}) == job_texts(job)[8:]


class _CtrlC(Progress):
    def on_line_done(self, job_index):
        super().on_line_done(job_index)
        if self.done == 120:
            raise KeyboardInterrupt


def test_ctrl_c_then_resume(job, monkeypatch):
    """Ctrl-C turns the heaters off but the board keeps running: the resumed run finds it
    did not reset, yet its heaters are off, so it rebuilds the state like after a reset."""
    monkeypatch.setattr(host, "Progress", _CtrlC)
    name = fresh_name()
    with pytest.raises(StreamInterrupted) as e:
        stream(job, sim_url(name), StreamOptions(timeout=2.0))
    assert e.value.board_reset is False and e.value.heaters_confirmed
    fw = firmware(name)
    with pytest.raises(JobError, match="did not reset, but its heaters are off"):
        _resume(job, name, e.value.resume_from_line)
    report = _resume(job, name, e.value.resume_from_line, z_unmoved=True)
    assert report.board_reset is False and "M109 S210" in report.preamble and "G28 X Y" in report.preamble
    ran = job_log(fw, {2: report.preamble})
    k = len(ran) - (len(job_texts(job)) - report.resumed_from + 1)   # where the resumed run began
    assert ran[k - len(SHUTDOWN):k] == SHUTDOWN                # the Ctrl-C's own commands
    assert ran[:k - len(SHUTDOWN)] + ran[k:] == job_texts(job)


def test_a_counter_that_does_not_fit_is_refused(job):
    name = fresh_name()
    e = _fail(job, sim_url(name, drop_after=150))
    took = _ran(firmware(name), 0)                           # safe mode: nothing left in flight
    with pytest.raises(JobError, match=f"the printer did not reset, and the last line it took is command line {took}"):
        _resume(job, name, took + 10)
    with pytest.raises(JobError, match=rf"it has taken lines up to {took} \(its line counter: N\d+\), more than"):
        _resume(job, name, took - 100)
    assert _resume(job, name, e.resume_from_line).resumed_from == took + 1   # still resumable
    assert job_log(firmware(name)) == job_texts(job)


def test_a_board_that_had_every_line_gets_nothing(monkeypatch):
    lines = ["G28", "G1 X10 F3000", "G1 X20", "G1 X30"]
    name = fresh_name()
    e = _fail(lines, sim_url(name, drop_after=6))        # M110, the poll, G28, X10, X20, X30
    report = _resume(lines, name, e.resume_from_line)
    assert (report.resumed_from, report.lines_sent, report.board_reset) == (5, 0, False)
    assert job_log(firmware(name)) == job_texts(lines)


@pytest.mark.parametrize("start", [0, 1, 299, 1200])
def test_a_resume_times_its_lines_from_the_state_it_knows(start):
    """A resumed run follows the job's motion from the resume plan's state instead of
    from line 1 again (a pass over a 100k-line job costs a second, each resume): the
    timing of every line it sends is the same."""
    from printer.motion import motions, state_before
    texts = job_texts(synthetic_job(moves=1500, layers=8, seed=4))
    full = motions(texts)
    part = motions(texts, start, state_before(texts, start))
    assert len(part) == len(full) and part[start:] == full[start:]
