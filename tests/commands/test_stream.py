"""`qr3d stream FILE --port PORT`: exit statuses, messages, resume, Ctrl-C,
log, each option against the simulated firmware's log."""
import argparse
import re
import time

import pytest

import printer.host as host
from printer.progress import Progress
from printer.protocol_sim import REGISTRY
from qr3d_slice.cli import main
from qr3d_slice.commands.streaming import add_stream_arguments
from support.sim import executed_texts, firmware, fresh_name, job_texts, sim_url


@pytest.fixture
def stream_cmd(tmp_path):
    """qr3d stream of G-code lines written to a file, with the given flags;
    the exit status."""
    def run(lines, port, *flags, timeout=0.3):
        f = tmp_path / f"job{len(list(tmp_path.iterdir()))}.gcode"
        f.write_text("\n".join(lines) + "\n")
        return main(["stream", str(f), "--port", port, "--timeout", str(timeout), *flags])
    return run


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


def test_job_prints(job1500, capsys, stream_cmd):
    name = fresh_name()
    assert stream_cmd(job1500, sim_url(name)) == 0
    assert executed_texts(firmware(name)) == job_texts(job1500)
    err = capsys.readouterr().err
    assert "qr3d: sent" in err and "Traceback" not in err


def test_disconnect_then_resume_runs_every_line_once(job3000, capsys, stream_cmd):
    first = fresh_name()
    t0 = time.monotonic()
    rc = stream_cmd(job3000, sim_url(first, disconnect_after=900))
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert rc == 1 and elapsed < 5
    assert err.startswith("qr3d: error: lost connection") and "Traceback" not in err
    m = re.search(r"last acknowledged line: (\d+) of (\d+)", err)
    resume = int(re.search(r"--resume-from-line (\d+)", err).group(1))
    # the advice is the first line that may not have run if the board reset:
    # the acknowledged moves still in its planner (at most 15) count as lost
    assert m and int(m.group(1)) - 15 <= resume <= int(m.group(1)) + 1
    ran_before = executed_texts(firmware(first))
    job = job_texts(job3000)
    assert ran_before[:resume - 1] == job[:resume - 1]

    # a new board (the sim's: a reset) runs the rest from there, after the
    # preamble that rebuilds heaters and position (--z-unmoved: nothing moved)
    second = fresh_name()
    rc = stream_cmd(job3000, sim_url(second), "--resume-from-line", str(resume), "--z-unmoved")
    assert rc == 0, capsys.readouterr().err
    ran_after = executed_texts(firmware(second))
    assert ran_after[-(len(job) - resume + 1):] == job[resume - 1:]


@pytest.mark.parametrize("fault,message", [
    ("halt_after", "Printer halted. kill() called!"),
    ("runaway_after", "Thermal Runaway, system stopped! Heater_ID: 0"),
])
@pytest.mark.parametrize("fast", [False, True], ids=["safe", "fast"])
def test_firmware_halt_stops_the_job(job1500, capsys, fault, message, fast, stream_cmd):
    name = fresh_name()
    rc = stream_cmd(job1500, sim_url(name, **{fault: 400}), *(["--fast"] if fast else []))
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("qr3d: error: the printer stopped: ") and message in err
    assert "Printer halted" in err and "--resume-from-line" in err and "Traceback" not in err
    fw = firmware(name)
    assert fw.lines_done == 400
    # the host stops within one line: at most the lines already in flight reached it
    assert fw.stats["received_after_halt"] <= (2 if fast else 1)


def test_printer_that_stops_answering(job1500, capsys, stream_cmd):
    name = fresh_name()
    t0 = time.monotonic()
    rc = stream_cmd(job1500, sim_url(name, hang_after=300), timeout=0.2)
    err = capsys.readouterr().err
    assert rc == 1 and time.monotonic() - t0 < 5
    assert err.startswith("qr3d: error: the printer stopped responding") and "Traceback" not in err
    assert "last acknowledged line: 298 of" in err      # M110 and one M105 poll were lines 1-2


def test_missing_port(job1500, capsys, stream_cmd):
    rc = stream_cmd(job1500, "/dev/ttyNOPE")
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("qr3d: error: cannot open /dev/ttyNOPE: no such port")
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bad_sim_url_and_resume_range(job1500, capsys, stream_cmd):
    assert stream_cmd(job1500, "sim://?bogus=1") == 2
    assert stream_cmd(job1500, "sim://", "--resume-from-line", str(10 ** 6)) == 2
    err = capsys.readouterr().err
    assert "unknown option 'bogus'" in err and "has command lines 1-" in err and "Traceback" not in err


def test_qr3d_stream_command(tmp_path, capsys):
    from qr3d_slice.cli import main
    f = tmp_path / "job.gcode"
    f.write_text("G28\nG1 X10 F3000\n")
    assert main(["stream", str(f), "--port", "/dev/ttyNOPE"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qr3d: error: cannot open /dev/ttyNOPE") and "Traceback" not in err
    name = fresh_name()
    rc = main(["stream", str(f), "--port", sim_url(name), "--timeout", "1"])
    assert rc == 0 and capsys.readouterr().err.startswith("qr3d: sent 2 lines from ")
    assert executed_texts(firmware(name)) == ["G28", "G1 X10 F3000"]
    assert firmware(name).port.baudrate == 250000          # the profile's baud
    name = fresh_name()
    assert main(["stream", str(f), "--port", sim_url(name), "--baud", "115200"]) == 0
    assert firmware(name).port.baudrate == 115200
    # --profile: the default baud is that profile's
    assert main(["profiles", "show", "zortrax-m200-abs", "--set", "printer.baud=57600"]) == 0
    prof = tmp_path / "slow.toml"
    prof.write_text(capsys.readouterr().out)
    name = fresh_name()
    assert main(["stream", str(f), "--port", sim_url(name), "--profile", str(prof)]) == 0
    assert firmware(name).port.baudrate == 57600
    capsys.readouterr()
    assert main(["stream", str(tmp_path / "none.gcode"), "--port", "sim://"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qr3d: error: ") and "none.gcode" in err and "Traceback" not in err


def test_ctrl_c_turns_heaters_off(job3000, capsys, monkeypatch, stream_cmd):
    class Interrupting(Progress):
        def on_line_done(self, job_index):
            super().on_line_done(job_index)
            if self.done == 500:
                raise KeyboardInterrupt

    monkeypatch.setattr(host, "Progress", Interrupting)
    name = fresh_name()
    rc = stream_cmd(job3000, sim_url(name))
    err = capsys.readouterr().err
    assert rc == 130
    assert err.startswith("qr3d: interrupted: stopped sending; turning heaters, fan and motors off\n")
    assert "last acknowledged line: 500 of" in err and "Traceback" not in err
    assert "did not confirm heaters off" not in err
    assert "--resume-from-line 501" in err
    ran = [e.text for e in firmware(name).executed if e.known]
    assert ran[-4:] == ["M104 S0", "M140 S0", "M107", "M84"]
    job_ran = executed_texts(firmware(name))[:-4]
    assert job_ran == job_texts(job3000)[:len(job_ran)] and len(job_ran) in (500, 501)


def test_log_file_keeps_both_directions(tmp_path, capsys, stream_cmd):
    log = tmp_path / "link.log"
    lines = ["G28", "M104 S200", "G1 X10 F3000"]
    rc = stream_cmd(lines, sim_url(fresh_name(), corrupt=0.3, seed=4), "--log", str(log))
    assert rc == 0
    text = log.read_text()
    stamp = r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3} +\d+\.\d{6} "
    assert re.search(stamp + r"> N\d+ G28\*\d+", text)
    assert re.search(stamp + r"< ok", text)
    assert re.search(stamp + r"< \S*start", text)
    assert re.search(stamp + r"# ", text)


def test_every_flag_reaches_the_host(tmp_path, monkeypatch):
    """The flags become the host's StreamOptions (each option's effect on the
    link is tested against the simulated firmware in tests/printer_host)."""
    import printer
    from printer import StreamOptions, StreamReport
    from printer.safety import MachineLimits
    seen = {}

    def fake_stream(lines, port, options, **kw):
        seen.update(port=port, options=options)
        return StreamReport(len(lines), 0.0, 0, 0, ())

    monkeypatch.setattr(printer, "stream", fake_stream)
    f = tmp_path / "job.gcode"
    f.write_text("G28\n")
    assert main(["stream", str(f), "--port", "sim://x", "--baud", "9600", "--fast",
                 "--resume-from-line", "1", "--log", str(tmp_path / "l.log"),
                 "--timeout", "2.5", "--z-unmoved"]) == 0
    limits = MachineLimits(285, 110, (0.0, 200.0), (0.0, 200.0), (0.0, 180.0))
    assert seen == {"port": "sim://x", "options": StreamOptions(
        baud=9600, fast=True, resume_from_line=1, log=str(tmp_path / "l.log"), timeout=2.5,
        z_unmoved=True, limits=limits)}



def test_dangerous_gcode_is_refused_before_a_byte_is_sent(tmp_path, capsys):
    """The issue's file: a nozzle at 400 degrees, a bed at 200, a move out of
    the build volume.  Nothing reaches the printer."""
    f = tmp_path / "h.gcode"
    f.write_text("M104 S400\nM140 S200\nG1 X500 Z300\n")
    name = fresh_name()
    assert main(["stream", str(f), "--port", sim_url(name)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"qr3d: error: {f}: line 1 (file line 1): M104 S400: nozzle target 400")
    assert name not in REGISTRY                     # the port was never opened
    for text, phrase in (("M140 S200", "bed target 200"), ("G28\nG1 X500 Z300", "X 500")):
        f.write_text(text + "\n")
        assert main(["stream", str(f), "--port", sim_url(fresh_name())]) == 2
        assert phrase in capsys.readouterr().err


def test_stream_checks_against_the_given_profile(tmp_path, capsys):
    """--profile: another printer's limits (here a lower nozzle maximum)."""
    assert main(["profiles", "show", "zortrax-m200-abs", "--set", "printer.max_nozzle_c=250",
                 "--set", "material.nozzle_c=240"]) == 0
    prof = tmp_path / "cool.toml"
    prof.write_text(capsys.readouterr().out)
    f = tmp_path / "warm.gcode"
    f.write_text("M104 S260\n")
    assert main(["stream", str(f), "--port", sim_url(fresh_name()), "--profile", str(prof)]) == 2
    assert "above the printer's maximum 250" in capsys.readouterr().err
    assert main(["stream", str(f), "--port", sim_url(fresh_name())]) == 0
