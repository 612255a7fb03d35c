"""printer.stream(): the library API -- report, options, errors -- against sim://."""
import pickle
import re
import time

import pytest

import printer.host as host
from printer import (JobError, JobFailed, PortError, StreamError, StreamInterrupted, StreamOptions,
                     StreamReport, stream)
from printer.progress import Progress
from printer.protocol_sim import REGISTRY
from printer.sample import synthetic_job
from support.sim import executed_texts, firmware, fresh_name, job_log, job_texts, sim_url

SHUTDOWN = ["M104 S0", "M140 S0", "M107", "M84"]


@pytest.fixture(scope="module")
def job():
    return synthetic_job(moves=200, layers=4, seed=3)


def _max_in_flight(transcript: str) -> int:
    """Most numbered lines sent and not yet answered by an ok, while streaming the job
    (between the handshake's "ready" and the end-of-job recovery)."""
    most = pending = 0
    streaming = False
    for row in transcript.splitlines():
        tag, text = re.match(r"\S+ +\S+ (.) (.*)", row).groups()
        if tag == "#":
            if text.startswith("ready"):
                streaming = True
            elif text.startswith("recovery"):
                break
        elif streaming and tag == ">" and re.match(r"N\d+ ", text):
            pending += 1
            most = max(most, pending)
        elif streaming and tag == "<" and text.startswith("ok"):
            pending -= 1
    return most


def test_clean_job_report(job, capsys):
    name = fresh_name()
    report = stream(job, sim_url(name), StreamOptions(timeout=2.0), source="job.gcode", progress=False)
    fw = firmware(name)
    assert isinstance(report, StreamReport)
    assert report.lines_sent == len(job_texts(job))
    assert executed_texts(fw) == job_texts(job)              # every line, in order
    ns = [e.n for e in fw.executed if e.known and not e.text.startswith("M110")]
    assert None not in ns and ns == sorted(set(ns))          # each number ran once
    assert (report.resends, report.recoveries, report.anomalies) == (0, 0, ())
    assert report.seconds > 0
    assert capsys.readouterr().err == ""                     # progress=False: silent
    assert not fw.port.is_open                               # closed on the way out


@pytest.mark.parametrize("fast,window", [(False, 1), (True, 2)], ids=["safe", "fast"])
def test_fast_keeps_two_lines_in_flight(job, tmp_path, fast, window):
    log = tmp_path / "link.log"
    name = fresh_name()
    stream(job, sim_url(name), StreamOptions(fast=fast, timeout=2.0, log=str(log)), progress=False)
    assert executed_texts(firmware(name)) == job_texts(job)
    assert _max_in_flight(log.read_text()) == window


def test_resume_from_line(job, capsys, monkeypatch):
    monkeypatch.setattr(host, "BOOT_WAIT", 0.3)   # the second run finds the board running: no banner
    # A fresh board is a board that reset: a part is on the bed at line 50, so the host
    # refuses unless told nothing moved, then rebuilds the state first (test_printer_resume).
    name = fresh_name()
    want = job_texts(job)
    with pytest.raises(JobError, match="--resume-from-line 50: the printer has reset"):
        stream(job, sim_url(name), StreamOptions(resume_from_line=50, timeout=2.0), source="job.gcode")
    assert executed_texts(firmware(name)) == []
    report = stream(job, sim_url(name), StreamOptions(resume_from_line=50, timeout=2.0, z_unmoved=True),
                    source="job.gcode")
    assert job_log(firmware(name), {1: report.preamble}) == want[49:]
    assert report.lines_sent == len(want) - 49 and report.resumed_from == 50 and report.board_reset
    assert f"qr3d: resuming at line 50 of {len(want)} (file line " in capsys.readouterr().err


def test_log_appends_a_transcript(job, tmp_path):
    log = tmp_path / "link.log"
    log.write_text("earlier run\n")
    url = sim_url(fresh_name())
    stream(job, url, StreamOptions(log=str(log), timeout=2.0), source="job.gcode", progress=False)
    text = log.read_text()
    assert text.startswith("earlier run\n")
    assert f"# qr3d stream job.gcode to {url} at 250000 baud, safe mode, lines 1-{len(job_texts(job))}" in text
    assert re.search(r" > N\d+ G28\*\d+\n", text) and re.search(r" < ok\n", text)


def test_baud_and_timeout_reach_the_port(job):
    name = fresh_name()
    stream(job[:12], sim_url(name), StreamOptions(baud=115200, timeout=0.7), progress=False)
    assert (firmware(name).port.baudrate, firmware(name).port.write_timeout) == (115200, 0.7)
    name = fresh_name()
    stream(job[:12], sim_url(name), progress=False)
    assert (firmware(name).port.baudrate, firmware(name).port.write_timeout) == (250000, 10.0)


@pytest.mark.parametrize("lines,options,message", [
    (["G28", "M117 a*b"], StreamOptions(), "job.gcode: line 2 of the file contains '*'"),
    (["; only a comment", ""], StreamOptions(), "job.gcode: no G-code commands to send"),
    (["G28", "G1 X1"], StreamOptions(resume_from_line=3), "--resume-from-line 3: job.gcode has command lines 1-2"),
    (["G28", "G1 X1"], StreamOptions(resume_from_line=0), "--resume-from-line 0: job.gcode has command lines 1-2"),
    (["G28"], StreamOptions(timeout=0), "--timeout must be positive"),
    (["G28"], StreamOptions(log="/nonexistent-dir/link.log"), "cannot write the log /nonexistent-dir/link.log"),
], ids=["star", "empty", "resume-high", "resume-zero", "timeout", "log"])
def test_job_errors_send_nothing(lines, options, message):
    name = fresh_name()
    with pytest.raises(JobError) as e:
        stream(lines, sim_url(name), options, source="job.gcode")
    assert str(e.value).startswith(message)
    assert name not in REGISTRY                  # the port was never opened


@pytest.mark.parametrize("port,message", [
    ("/dev/ttyNOPE", "cannot open /dev/ttyNOPE: no such port"),
    ("sim://?bogus=1", "unknown option 'bogus'"),
])
def test_port_errors(job, port, message):
    with pytest.raises(PortError, match=re.escape(message)) as e:
        stream(job, port)
    assert isinstance(e.value, StreamError)


def test_link_failure_is_job_failed(job):
    name = fresh_name()
    with pytest.raises(JobFailed) as e:
        stream(job, sim_url(name, disconnect_after=120), StreamOptions(timeout=0.3), progress=False)
    msg = str(e.value)
    assert msg.startswith("lost connection to the printer") and e.value.reason in msg
    m = re.search(r"last acknowledged line: (\d+) of \d+.*resume with --resume-from-line (\d+)", msg)
    done = int(m.group(1))
    assert m and e.value.resume_from_line == int(m.group(2)) and e.value.board_reset is None
    # the advice counts the planner's moves as lost, in case the board resets
    assert done - 14 <= e.value.resume_from_line <= done + 1
    if e.value.resume_from_line <= done:
        assert f"{e.value.resume_from_line}-{done} may not have run yet" in msg
    assert len(executed_texts(firmware(name))) == done


class _RaiseAt(Progress):
    exc = RuntimeError("boom")

    def on_line_done(self, job_index):
        super().on_line_done(job_index)
        if self.done == 50:
            raise self.exc


def test_unexpected_exception_is_job_failed(job, tmp_path, monkeypatch):
    monkeypatch.setattr(host, "Progress", _RaiseAt)
    log = tmp_path / "link.log"
    with pytest.raises(JobFailed) as e:
        stream(job, sim_url(fresh_name()), StreamOptions(log=str(log), timeout=2.0))
    assert str(e.value).startswith("internal error (RuntimeError: boom); last acknowledged line: 50 of ")
    assert 50 - 14 <= e.value.resume_from_line <= 51     # planner moves counted as lost
    assert "# internal error:\nTraceback" in log.read_text()     # the traceback goes to the log only


@pytest.mark.parametrize("confirmed", [True, False])
def test_ctrl_c_is_stream_interrupted(job, monkeypatch, capsys, confirmed):
    class Interrupt(_RaiseAt):
        exc = KeyboardInterrupt()

    monkeypatch.setattr(host, "Progress", Interrupt)
    if not confirmed:
        monkeypatch.setattr(host.Link, "shutdown", lambda self, wait=3.0: False)
    name = fresh_name()
    with pytest.raises(StreamInterrupted) as e:
        stream(job, sim_url(name), StreamOptions(timeout=2.0))
    assert e.value.heaters_confirmed is confirmed and e.value.resume_from_line == 51
    assert "last acknowledged line: 50 of" in str(e.value) and "resume with --resume-from-line 51" in str(e.value)
    assert str(e.value).startswith("heaters, fan and motors off; " if confirmed else
                                   "the printer did not confirm heaters off; check it; ")
    ran = [x.text for x in firmware(name).executed if x.known]
    assert (ran[-4:] == SHUTDOWN) is confirmed
    assert capsys.readouterr().err.startswith("qr3d: interrupted: stopped sending;")   # said at once


def test_errors_pickle():
    for e in (JobFailed("lost", "last acknowledged line: 3 of 9", 4),
              StreamInterrupted("last acknowledged line: 3 of 9", 4, heaters_confirmed=True)):
        back = pickle.loads(pickle.dumps(e))
        assert (type(back), str(back), back.resume_from_line) == (type(e), str(e), 4)
    assert pickle.loads(pickle.dumps(e)).heaters_confirmed is True


def test_port_that_never_answers():
    import serial
    from printer.link import Link, NotResponding
    port = serial.serial_for_url(sim_url(fresh_name(), boot=1000))
    try:
        link = Link(port, timeout=0.2)
        t0 = time.monotonic()
        with pytest.raises(NotResponding, match="does not answer"):
            link.connect(boot_wait=0.2)
        assert time.monotonic() - t0 < 4
    finally:
        port.close()


@pytest.mark.parametrize("code,text,expected", [
    (16, "[Errno 16] could not open port /dev/ttyACM0: [Errno 16] Device or resource busy", "the port is busy"),
    (None, "Could not exclusively lock port /dev/ttyACM0: [Errno 11] Resource temporarily unavailable",
     "the port is busy"),
    (13, "[Errno 13] could not open port /dev/ttyACM0: [Errno 13] Permission denied", "dialout"),
    (2, "[Errno 2] could not open port /dev/ttyACM0: [Errno 2] No such file or directory", "no such port"),
])
def test_open_errors_are_explained(code, text, expected):
    import serial
    e = serial.SerialException(code, text) if code else serial.SerialException(text)
    msg = host.describe_open_error("/dev/ttyACM0", e)
    assert msg.startswith("cannot open /dev/ttyACM0: ") and expected in msg


def _heating_job():
    return ["M140 S60", "M104 S210", "M109 S210", "G28", "G1 X10 F3000", "G1 X20"]


class _CtrlCWhileHeating(Progress):
    """Ctrl-C while the firmware reports from inside the M109 wait."""
    at = None

    def on_temps(self, temps):
        super().on_temps(temps)
        cur, target = temps.get("T", (0, 0))
        if target == 210 and cur < 150 and _CtrlCWhileHeating.at is None:
            _CtrlCWhileHeating.at = time.monotonic()
            raise KeyboardInterrupt


@pytest.mark.parametrize("parser", [1, 0], ids=["emergency-parser", "no-emergency-parser"])
def test_ctrl_c_during_a_heating_wait(monkeypatch, parser):
    """Marlin reads no serial while M109 waits; M108 through EMERGENCY_PARSER ends the wait,
    then M104 S0 / M140 S0 run.  Without it the host says plainly it got no confirmation."""
    monkeypatch.setattr(host, "Progress", _CtrlCWhileHeating)
    _CtrlCWhileHeating.at = None
    name = fresh_name()
    # speed 10: the wait would take ~8 s, more than the host waits for confirmation
    with pytest.raises(StreamInterrupted) as e:
        stream(_heating_job(), sim_url(name, speed=10, emergency_parser=parser), StreamOptions(timeout=2.0))
    took = time.monotonic() - _CtrlCWhileHeating.at
    fw = firmware(name)
    ran = [x.text for x in fw.executed if x.known]
    if parser:
        assert e.value.heaters_confirmed and took < 1.0
        assert ran[ran.index("M109 S210") + 1:] == ["M108", "M104 S0", "M140 S0", "M107", "M84"]
        assert (fw.hotend.target, fw.bed.target) == (0, 0)
    else:
        assert not e.value.heaters_confirmed
        msg = str(e.value)
        assert msg.startswith("the printer did not confirm heaters off (it is in a heating wait (M109 S210)")
        assert "EMERGENCY_PARSER" in msg and msg.count("; check it") == 1
        assert "M104 S0" not in ran and fw.hotend.target == 210          # still waiting
