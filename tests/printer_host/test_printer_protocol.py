"""Line framing and response parsing (printer/protocol.py)."""
import pytest

from printer.gcode import GcodeError, parse_job
from printer.protocol import (Busy, Echo, Fatal, FirmwareError, LineError, Noise, Ok, Resend, Start,
                              Temps, Unknown, checksum, fence_line, fence_token, format_temps, frame,
                              parse_response, parse_temperatures, probe_line)


# Hand-computed XORs:
#   "N1 G28":  4E^31=7F ^20=5F ^47=18 ^32=2A ^38=12             -> 18
#   "N123 M105": 4E^31=7F ^32=4D ^33=7E ^20=5E ^4D=13 ^31=22 ^30=12 ^35=27 -> 39
#   "N0 M110 N0": 4E^30=7E ^20=5E ^4D=13 ^31=22 ^31=13 ^30=23 ^20=03 ^4E=4D ^30=7D -> 125
@pytest.mark.parametrize("body,cs", [("N1 G28", 18), ("N123 M105", 39), ("N0 M110 N0", 125), ("", 0)])
def test_checksum_hand_computed(body, cs):
    assert checksum(body) == cs


def test_frame():
    assert frame(1, "G28") == "N1 G28*18"
    assert frame(123, "M105") == "N123 M105*39"
    assert frame(0, "M110 N0") == "N0 M110 N0*125"


def test_probe_and_fence():
    assert probe_line(7) == "N7 M105*-1"       # -1 matches no uint8 checksum
    assert fence_line(12) == "M8888 Q12"
    assert fence_token('M8888 Q12') == 12
    assert fence_token("M8889 Q7") == 7         # hit by noise on the way: still a fence
    assert fence_token("888 Q6") is None        # a drained fence's tail is not
    assert fence_token("G1 X1") is None


@pytest.mark.parametrize("line,expected", [
    ("ok", Ok()),
    ("ok ", Ok()),
    ("ok N12 P15 B3", Ok(n=12, planner_free=15, queue_free=3, advanced=True)),
    ("ok P15 B3", Ok(n=None, planner_free=15, queue_free=3, advanced=True)),
    ("ok N0 P14 B0", Ok(n=0, planner_free=14, queue_free=0, advanced=True)),
])
def test_ok_variants(line, expected):
    assert parse_response(line) == expected


def test_ok_with_temperatures():
    r = parse_response("ok T:210.5 /210.0 B:60.1 /60.0 @:127 B@:0")
    assert isinstance(r, Ok) and r.n is None
    assert r.temps == {"T": (210.5, 210.0), "B": (60.1, 60.0)}


@pytest.mark.parametrize("line,n", [
    ("Resend: 12", 12), ("Resend:12", 12), ("Resend: N12", 12), ("rs 12", 12), ("rs N12", 12),
    ("RESEND: 3", 3),
])
def test_resend_variants(line, n):
    assert parse_response(line) == Resend(n)


@pytest.mark.parametrize("line", ["rs1x7&", "rs 4 #kq", "resend 30 fe", "ok 7#k", "ok q", "ok N12 P1 zz"])
def test_garbage_that_starts_like_an_answer_is_noise(line):
    """Garbage on the way back may begin with "ok" or "rs" (the simulator's did, 1 line in
    10,000).  The host trusts an ok (that a line was taken) and a Resend (where the
    firmware is), so only Marlin's whole forms count: a forged one could lose a line."""
    assert isinstance(parse_response(line), Noise)


@pytest.mark.parametrize("line,kind,last", [
    ("Error:checksum mismatch, Last Line: 41", "checksum", 41),
    ("Error:Line Number is not Last Line Number+1, Last Line: 41", "line_number", 41),
    ("Error:No Checksum with line number, Last Line: 0", "no_checksum", 0),
    ("Error:No Line Number with checksum, Last Line: 5", "no_line_number", 5),
])
def test_line_errors(line, kind, last):
    r = parse_response(line)
    assert isinstance(r, LineError) and r.kind == kind and r.last_line == last


@pytest.mark.parametrize("line", [
    "Error:Printer halted. kill() called!",
    "Error:Thermal Runaway, system stopped! Heater_ID: 0",
    "Error:Thermal Runaway, system stopped! Heater_ID: bed",
    "Error:MINTEMP triggered, system stopped! Heater_ID: 0",
    "Error:MAXTEMP triggered, system stopped! Heater_ID: bed",
    "Error:Heating failed, system stopped! Heater_ID: 0",
    "Error:Printer stopped due to errors. Fix the error and use M999 to restart.",
    "!! Emergency stop",
])
def test_fatal(line):
    assert isinstance(parse_response(line), Fatal)


def test_other_lines():
    assert parse_response("echo:busy: processing") == Busy("busy: processing")
    assert parse_response("busy: paused for user") == Busy("busy: paused for user")
    assert parse_response('echo:Unknown command: "M8888 Q3"') == Unknown("M8888 Q3")
    assert parse_response("echo:SD card ok") == Echo("SD card ok")
    assert parse_response("start") == Start()
    assert parse_response("\x00\xfe\xff\x1bstart") == Start()      # boot garbage in front
    assert isinstance(parse_response("Error:Some new complaint"), FirmwareError)
    assert isinstance(parse_response("\xfe\xffgarbage"), Noise)
    assert isinstance(parse_response("okay then"), Noise)   # not an "ok"


def test_temperature_reports():
    # periodic / M105 style
    assert parse_temperatures("T:21.4 /0.0 B:22.0 /0.0 @:0 B@:0") == {"T": (21.4, 0.0), "B": (22.0, 0.0)}
    # M109 wait style, no target for B here and W: countdown
    assert parse_temperatures(" T:183.60 E:0 W:?") == {"T": (183.6, None)}
    # multi extruder, chamber
    t = parse_temperatures("T:200.0 /200.0 B:60.0 /60.0 T0:200.0 /200.0 T1:25.0 /0.0 C:30.0 /0.0 @:0 B@:0 @0:0 @1:0")
    assert t["T0"] == (200.0, 200.0) and t["T1"] == (25.0, 0.0) and t["C"] == (30.0, 0.0)
    assert "@" not in t
    r = parse_response("T:183.60 /210.00 B:60.00 /60.00 @:127 B@:0 W:3")
    assert r == Temps({"T": (183.6, 210.0), "B": (60.0, 60.0)})
    assert format_temps({"B": (60.0, 60.0), "T": (209.6, 210.0)}) == "T:210/210 B:60/60"


def test_parse_job_strips_and_numbers():
    job = parse_job([
        ";FLAVOR:Marlin", "", "G28 ; home", "   ", ";LAYER:0", "G1 X1 Y1 E0.1", "N7 G1 X2*99",
        "M110 N5", ";LAYER:1", "  G1   X3  ", ";LAYER_COUNT:2",
    ])
    assert [c.text for c in job.commands] == ["G28", "G1 X1 Y1 E0.1", "G1 X2", "G1 X3"]
    assert [c.index for c in job.commands] == [1, 2, 3, 4]
    assert [c.layer for c in job.commands] == [None, 0, 0, 1]
    assert [c.source_line for c in job.commands] == [3, 6, 7, 10]
    assert job.dropped == 1 and job.layer_count == 2


def test_parse_job_rejects_long_lines():
    with pytest.raises(GcodeError, match="command line 1"):
        parse_job(["M117 " + "x" * 100])
