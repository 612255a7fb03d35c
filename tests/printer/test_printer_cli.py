"""run_stream / python -m printer: exit statuses, messages, resume, Ctrl-C, log."""
import argparse
import os
import re
import subprocess
import sys
import time

import pytest

import printer.cli as cli
from printer.cli import add_stream_arguments, run_stream
from printer.progress import Progress
from printer_helpers import args, executed_texts, firmware, fresh_name, job_texts, sim_url

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_add_stream_arguments():
    p = argparse.ArgumentParser()
    add_stream_arguments(p)
    a = p.parse_args(["--port", "sim://", "--baud", "115200", "--fast", "--resume-from-line", "12",
                      "--log", "x.log", "--timeout", "3"])
    assert (a.port, a.baud, a.fast, a.resume_from_line, a.log, a.timeout) == \
        ("sim://", 115200, True, 12, "x.log", 3.0)
    a = p.parse_args(["--port", "/dev/ttyUSB0"])
    assert (a.baud, a.fast, a.resume_from_line, a.log, a.timeout) == (None, False, 1, None, 10.0)
    with pytest.raises(SystemExit):
        p.parse_args([])                       # --port is required


def test_job_prints(job1500, capsys):
    name = fresh_name()
    assert run_stream(job1500, args(sim_url(name)), default_baud=250000, source="job.gcode") == 0
    assert executed_texts(firmware(name)) == job_texts(job1500)
    err = capsys.readouterr().err
    assert "qr3d: sent" in err and "Traceback" not in err


def test_disconnect_then_resume_runs_every_line_once(job3000, capsys):
    first = fresh_name()
    t0 = time.monotonic()
    rc = run_stream(job3000, args(sim_url(first, disconnect_after=900)), default_baud=250000,
                    source="job.gcode")
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert rc == 1 and elapsed < 5
    assert err.startswith("qr3d: error: lost connection") and "Traceback" not in err
    m = re.search(r"last acknowledged line: (\d+) of (\d+)", err)
    resume = int(re.search(r"--resume-from-line (\d+)", err).group(1))
    assert m and resume == int(m.group(1)) + 1
    ran_before = executed_texts(firmware(first))
    assert len(ran_before) == resume - 1

    second = fresh_name()
    rc = run_stream(job3000, args(sim_url(second), resume_from_line=resume), default_baud=250000,
                    source="job.gcode")
    assert rc == 0, capsys.readouterr().err
    assert ran_before + executed_texts(firmware(second)) == job_texts(job3000)


@pytest.mark.parametrize("fault,message", [
    ("halt_after", "Printer halted. kill() called!"),
    ("runaway_after", "Thermal Runaway, system stopped! Heater_ID: 0"),
])
@pytest.mark.parametrize("fast", [False, True], ids=["safe", "fast"])
def test_firmware_halt_stops_the_job(job1500, capsys, fault, message, fast):
    name = fresh_name()
    rc = run_stream(job1500, args(sim_url(name, **{fault: 400}), fast=fast), default_baud=250000,
                    source="job.gcode")
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("qr3d: error: the printer stopped: ") and message in err
    assert "Printer halted" in err and "--resume-from-line" in err and "Traceback" not in err
    fw = firmware(name)
    assert fw.lines_done == 400
    # the host stops within one line: at most the lines already in flight reached it
    assert fw.stats["received_after_halt"] <= (2 if fast else 1)


def test_printer_that_stops_answering(job1500, capsys):
    name = fresh_name()
    t0 = time.monotonic()
    rc = run_stream(job1500, args(sim_url(name, hang_after=300), timeout=0.2), default_baud=250000,
                    source="job.gcode")
    err = capsys.readouterr().err
    assert rc == 1 and time.monotonic() - t0 < 5
    assert err.startswith("qr3d: error: the printer stopped responding") and "Traceback" not in err
    assert "last acknowledged line: 298 of" in err      # M110 and one M105 poll were lines 1-2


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


def test_missing_port(job1500, capsys):
    rc = run_stream(job1500, args("/dev/ttyNOPE"), default_baud=250000, source="job.gcode")
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("qr3d: error: cannot open /dev/ttyNOPE: no such port")
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bad_sim_url_and_resume_range(job1500, capsys):
    assert run_stream(job1500, args("sim://?bogus=1"), default_baud=250000, source="j") == 2
    assert run_stream(job1500, args("sim://", resume_from_line=10 ** 6), default_baud=250000, source="j") == 2
    err = capsys.readouterr().err
    assert "unknown option 'bogus'" in err and "has command lines 1-" in err and "Traceback" not in err


def test_python_m_printer(tmp_path):
    f = tmp_path / "job.gcode"
    f.write_text("G28\nG1 X10 F3000\n")
    env = dict(os.environ, PYTHONPATH=ROOT)
    p = subprocess.run([sys.executable, "-m", "printer", str(f), "--port", "/dev/ttyNOPE"],
                       capture_output=True, text=True, env=env, cwd=str(tmp_path), timeout=60)
    assert p.returncode == 2
    assert p.stderr.startswith("qr3d: error: cannot open /dev/ttyNOPE") and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "printer", str(f), "--port", sim_url("m"), "--timeout", "1"],
                       capture_output=True, text=True, env=env, cwd=str(tmp_path), timeout=60)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([sys.executable, "-m", "printer", str(tmp_path / "none.gcode"), "--port", "sim://"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 2 and "cannot read" in p.stderr


def test_ctrl_c_turns_heaters_off(job3000, capsys, monkeypatch):
    class Interrupting(Progress):
        def on_line_done(self, job_index):
            super().on_line_done(job_index)
            if self.done == 500:
                raise KeyboardInterrupt

    monkeypatch.setattr(cli, "Progress", Interrupting)
    name = fresh_name()
    rc = run_stream(job3000, args(sim_url(name)), default_baud=250000, source="job.gcode")
    err = capsys.readouterr().err
    assert rc == 130
    assert "interrupted" in err and "last acknowledged line: 500 of" in err and "Traceback" not in err
    assert "--resume-from-line 501" in err
    ran = [e.text for e in firmware(name).executed if e.known]
    assert ran[-4:] == ["M104 S0", "M140 S0", "M107", "M84"]
    job_ran = executed_texts(firmware(name))[:-4]
    assert job_ran == job_texts(job3000)[:len(job_ran)] and len(job_ran) in (500, 501)


def test_log_file_keeps_both_directions(tmp_path, capsys):
    log = tmp_path / "link.log"
    lines = ["G28", "M104 S200", "G1 X10 F3000"]
    rc = run_stream(lines, args(sim_url(fresh_name(), corrupt=0.3, seed=4), log=str(log)),
                    default_baud=250000, source="j")
    assert rc == 0
    text = log.read_text()
    stamp = r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3} +\d+\.\d{6} "
    assert re.search(stamp + r"> N\d+ G28\*\d+", text)
    assert re.search(stamp + r"< ok", text)
    assert re.search(stamp + r"< \S*start", text)
    assert re.search(stamp + r"# ", text)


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
    msg = cli.describe_open_error("/dev/ttyACM0", e)
    assert msg.startswith("cannot open /dev/ttyACM0: ") and expected in msg
