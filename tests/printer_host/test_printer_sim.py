"""The simulated Marlin behind sim:// answers as Marlin 2.1 does."""
import re
import threading
import time

import pytest
import serial

import printer  # noqa: F401
from printer.progress import Progress
from printer.gcode import parse_job
from printer.protocol import frame
from support.sim import fresh_name, sim_url


def _open(**params):
    s = serial.serial_for_url(sim_url(fresh_name("s"), **params), timeout=0.05)
    _read_until(s, b"SD init fail\n")
    return s


def _read_until(s, marker, limit=3.0, count=1):
    buf = b""
    end = time.monotonic() + limit
    while buf.count(marker) < count and time.monotonic() < end:
        buf += s.read(256)
    return buf


def _lines(s, wait=0.15):
    time.sleep(wait)
    return s.read(s.in_waiting or 1).decode("latin-1").splitlines()


def test_boot_banner_and_registry():
    name = fresh_name("s")
    with serial.serial_for_url(sim_url(name), timeout=0.05) as s:
        out = _read_until(s, b"SD init fail\n")
        assert b"start\n" in out and b"echo:Marlin 2.1" in out
        assert s.firmware is printer.protocol_sim.REGISTRY[name]


def test_line_protocol():
    with _open() as s:
        s.write(b"N0 M110 N0*125\n")
        assert _lines(s) == ["ok"]
        s.write(b"N1 G28*19\n")                          # right is *18
        assert _lines(s) == ["Error:checksum mismatch, Last Line: 0", "Resend: 1", "ok"]
        s.write(b"N2 G28*17\n")
        assert _lines(s) == ["Error:Line Number is not Last Line Number+1, Last Line: 0", "Resend: 1", "ok"]
        s.write(b"N1 G28\n")
        assert _lines(s) == ["Error:No Checksum with line number, Last Line: 0", "Resend: 1", "ok"]
        s.write(frame(1, "G28").encode() + b"\n")
        assert _lines(s) == ["ok"]
        s.write(b"G1 X5 F3000\n")                        # unnumbered lines are accepted
        s.write(b"M8888 Q1\n")
        assert _lines(s) == ["ok", 'echo:Unknown command: "M8888 Q1"', "ok"]
        s.write(frame(2, "M105").encode() + b"\n")
        assert _lines(s)[0].startswith("ok T:")
        ex = s.firmware.executed
        assert [(e.n, e.text) for e in ex][:3] == [(0, "M110 N0"), (1, "G28"), (None, "G1 X5 F3000")]


def test_advanced_ok_and_case_insensitive_parser():
    with _open(advanced_ok=1) as s:
        s.write(b"N0 M110 N0*125\n")
        assert _lines(s) == ["ok N0 P15 B3"]
        line = frame(1, "G1 X10 F6000")
        s.write(("n" + line[1:]).encode() + b"\n")       # 'N' hit by noise: runs unnumbered
        assert _lines(s) == ["ok P14 B3"]
        assert s.firmware.executed[-1].n is None and s.firmware.executed[-1].text == "G1 X10 F6000"
        assert s.firmware.last_N == 0


def test_rx_drain_can_cut_a_line_and_its_tail_runs():
    with _open() as s:
        s.write(b"N0 M110 N0*125\n")
        _lines(s)
        # a refused line with the next line's "N2 " already in the RX buffer
        s.write(b"N1 G28*19\nN2 ")
        time.sleep(0.1)
        s.write(b"G1 X7 F3000*99\n")
        out = _lines(s)
        assert out == ["Error:checksum mismatch, Last Line: 0", "Resend: 1", "ok", "ok"]
        assert s.firmware.executed[-1].n is None and s.firmware.executed[-1].text == "G1 X7 F3000"


def test_newer_marlin_drops_repeats_silently():
    with _open(dup_tolerant=1) as s:
        s.write(b"N0 M110 N0*125\n")                   # M110 sets the counter again when it runs
        assert _lines(s) == ["ok"]
        s.write(frame(1, "G28").encode() + b"\n")
        assert _lines(s) == ["ok"]
        s.write(frame(1, "G28").encode() + b"\n")
        assert _lines(s) == []


def test_heating_waits_report_temperatures():
    with _open(speed=200) as s:
        s.write(b"M104 S215\nM109 S215\n")
        out = _read_until(s, b"ok\n", limit=5, count=2).decode().splitlines()
        reports = [l for l in out if l.startswith("T:")]
        assert len(reports) >= 5 and "/215.00" in reports[0]
        assert any("busy: processing" in l for l in out)
        assert abs(s.firmware.hotend.temp - 215) <= 1


def test_planner_and_queue_limit_oks():
    """16-block planner (15 usable) + 4-command queue: long moves are acked as they plan."""
    with _open(speed=1) as s:
        for i in range(25):
            s.write(b"G1 X%d F60\n" % ((i + 1) % 2))   # 1 s each at speed 1
            time.sleep(0.005)
        time.sleep(0.2)
        out = s.read(s.in_waiting).decode().splitlines()
        assert out.count("ok") == 15
        fw = s.firmware
        # the 16th waits for the planner; Marlin does not read serial while a
        # command blocks, so the rest wait in the RX buffer
        assert fw.current is not None and len(fw.queue) == 0 and len(fw.rx) == 90
        time.sleep(1.0)                                  # the first move is done
        assert s.read(s.in_waiting).decode().splitlines() == ["ok"]
        assert len(fw.queue) == 3 and len(fw.rx) == 50   # refilled the 4-line queue, one runs
        assert fw.stats["rx_overflow"] == 0
        s.write(b"G1 X0 F60\n" * 10)
        time.sleep(0.1)
        assert fw.stats["rx_overflow"] == 50 + 100 - 128


def test_byte_rate_emulation():
    with _open(baud=9600) as s:                                 # 960 bytes/s
        t0 = time.monotonic()
        s.write(b"M8888 Q1\n" * 10)                      # 90 bytes -> ~94 ms
        out = _read_until(s, b"ok\n", limit=3, count=10)
        # 90 bytes there, 10 x 31 bytes back, both at 960 bytes/s
        assert out.count(b"ok") == 10 and 0.35 < time.monotonic() - t0 < 1.5


def test_faults_disconnect_and_halt():
    with _open(disconnect_after=3) as s:
        s.write(b"N0 M110 N0*125\n" + b"".join(frame(i, "G28").encode() + b"\n" for i in (1, 2, 3)))
        time.sleep(0.2)
        s.read(1000)
        with pytest.raises(serial.SerialException):
            s.write(frame(4, "G28").encode() + b"\n")
        with pytest.raises(serial.SerialException):
            s.read(1)
    with _open(runaway_after=2) as s:
        s.write(b"N0 M110 N0*125\n" + frame(1, "G28").encode() + b"\n")
        out = _lines(s, 0.2)
        assert out[-2:] == ["Error:Thermal Runaway, system stopped! Heater_ID: 0",
                            "Error:Printer halted. kill() called!"]
        s.write(frame(2, "G28").encode() + b"\n")
        assert _lines(s) == [] and s.firmware.stats["received_after_halt"] == 1


def test_close_stops_the_thread():
    before = {t for t in threading.enumerate() if t.name == "sim-marlin"}
    s = _open()
    s.write(b"G1 X10 F60\n")
    s.close()
    after = {t for t in threading.enumerate() if t.name == "sim-marlin"}
    assert after <= before and not s.is_open


def test_progress_line_and_quiet_when_not_a_tty():
    import io
    job = parse_job([";LAYER_COUNT:3", ";LAYER:0", "G1 X1", ";LAYER:1", "G1 X2", ";LAYER:2", "G1 X3", "G1 X4"])
    now = [100.0]
    buf = io.StringIO()
    p = Progress(job, 0, stream=buf, tty=False, clock=lambda: now[0], log_interval=30)
    p.on_temps({"T": (200.4, 210.0), "B": (60.0, 60.0)})
    now[0] += 10
    p.on_line_done(0)
    p.on_line_done(1)
    assert buf.getvalue() == ""                          # quiet between log lines
    line = p.line(120)
    # layers shown from 1: line 2 is in ;LAYER:1, the second layer
    assert "50.0%" in line and "2/4" in line and "layer 2/3" in line and "T:200/210 B:60/60" in line
    assert "00:00:10 eta 00:00:10" in line
    now[0] += 25
    p.on_line_done(2)
    assert buf.getvalue().count("\n") == 1 and buf.getvalue().startswith("qr3d:  75.0%")
    tty = io.StringIO()
    p = Progress(job, 0, stream=tty, tty=True, clock=lambda: now[0])
    p.on_line_done(0)
    p.finish()
    assert tty.getvalue().startswith("\r[") and tty.getvalue().endswith("\n") and "\n" not in tty.getvalue()[:-1]


def test_progress_shows_raft_layers_apart():
    """Cura numbers a raft's layers -3..-1 and counts them in LAYER_COUNT."""
    job = parse_job([";LAYER_COUNT:5", ";LAYER:-3", "G1 X1", ";LAYER:-2", "G1 X2", ";LAYER:-1", "G1 X3",
                     ";LAYER:0", "G1 X4", ";LAYER:1", "G1 X5"])
    p = Progress(job, 0, tty=False, clock=lambda: 0.0)
    shown = []
    for i in range(5):
        p.on_line_done(i)
        shown.append(re.search(r"(raft|layer) \d+/\d+", p.line(200)).group(0))
    assert shown == ["raft 1/3", "raft 2/3", "raft 3/3", "layer 1/2", "layer 2/2"]


def test_drop_keeps_the_board_running_and_reopening_reaches_it():
    name = fresh_name("s")
    with serial.serial_for_url(sim_url(name, speed=1, drop_after=3), timeout=0.05) as s:
        _read_until(s, b"SD init fail\n")
        s.write(b"N0 M110 N0*125\n")
        assert _lines(s) == ["ok"]
        # two 0.5 s moves: the second one's ok is lost with the port, a third is queued
        for i in (1, 2, 3):
            s.write(frame(i, f"G1 X{10 * i} F1200").encode() + b"\n")
            time.sleep(0.05)
        out = _lines(s, 0.1)
        assert out == ["ok"]
        with pytest.raises(serial.SerialException):
            s.write(b"M105\n")
    fw = s.firmware
    with serial.serial_for_url(sim_url(name), timeout=0.05) as s:     # the same board again
        assert s.firmware is fw and fw.session == 1 and fw.resets == 0
        s.write(b"N99999999 M105*-1\n")                          # where is its counter?
        assert _lines(s, 0.3) == ["Error:Line Number is not Last Line Number+1, Last Line: 3",
                                  "Resend: 4", "ok"]
        assert [(e.n, e.session) for e in fw.executed] == [(0, 0), (1, 0), (2, 0), (3, 0)]


def test_reset_loses_the_planner_and_what_came_after_it():
    with _open(speed=1, reset_after=5, boot=0.05) as s:
        s.write(b"N0 M110 N0*125\n")
        assert _lines(s) == ["ok"]
        s.write(frame(1, "M104 S200").encode() + b"\n")
        time.sleep(0.05)
        for i, cmd in enumerate(["G1 X5 F600", "M106 S255", "G1 X10 F600"], 2):
            s.write(frame(i, cmd).encode() + b"\n")
            time.sleep(0.05)
        out = _read_until(s, b"SD init fail\n").decode("latin-1").splitlines()
        assert out[:4] == ["ok", "ok", "ok", "ok"] and out[4].endswith("start")
        fw = s.firmware
        # the first move still ran (0.5 s of 1): it and everything after it are undone
        assert [e.text for e in fw.executed] == ["M110 N0", "M104 S200"]
        assert [e.text for e in fw.lost] == ["G1 X5 F600", "M106 S255", "G1 X10 F600"]
        assert (fw.resets, fw.last_N, fw.hotend.target) == (1, 0, 0)


@pytest.mark.parametrize("parser", [True, False])
def test_emergency_parser_ends_a_heating_wait(parser):
    with _open(speed=20, emergency_parser=int(parser)) as s:
        s.write(b"M109 S200\n")
        time.sleep(0.2)
        s.write(b"M108\nM104 S0\n")
        out = _read_until(s, b"ok\n", limit=0.5, count=3).decode().splitlines()
        ran = [e.text for e in s.firmware.executed]
        if parser:
            assert out.count("ok") == 3 and ran == ["M109 S200", "M108", "M104 S0"]
            assert s.firmware.hotend.temp < 150               # the wait ended long before 200
        else:
            assert "ok" not in out and ran == [] and s.firmware.hotend.target == 200
