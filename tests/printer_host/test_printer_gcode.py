"""printer/gcode.py: what a command may contain (ASCII only, a BOM dropped) and
how long it may be (the limit the message states is the one applied)."""

import pytest

from printer.errors import JobError
from printer.gcode import FRAMING, MAX_COMMAND, GcodeError, parse_job
from printer.host import StreamOptions, stream
from printer.protocol import MAX_LINE, checksum, frame


def refused(lines) -> str:
    with pytest.raises(GcodeError) as ei:
        parse_job(lines)
    return str(ei.value)


# ---------------------------------------------------------------- what a command becomes

def test_numbers_checksums_spaces_and_m110_are_normalised():
    """A file's own N and checksum go (the host renumbers), runs of spaces and tabs
    become one space, M110 lines are dropped (they would renumber the firmware):
    each rule also where its cheap pre-test must not skip it."""
    job = parse_job(["N5  G1\tX1   Y2*77", "N7 G28*12 ; home", "n8 G1 X1", "G1  X1 ;LAYER:3",
                     "m110 N0", "M110", "M1100 S1", "N9 M110 N0*4", "N10 *34", "NX1"])
    assert [c.text for c in job.commands] == ["G1 X1 Y2", "G28", "n8 G1 X1", "G1 X1", "M1100 S1",
                                              "", "NX1"]
    assert job.dropped == 3
    assert [c.index for c in job.commands] == list(range(1, 8))
    assert [c.source_line for c in job.commands] == [1, 2, 3, 4, 7, 9, 10]
    assert [c.layer for c in job.commands] == [None, None, None, 3, 3, 3, 3]   # from its comment on


# ---------------------------------------------------------------- text that is not ASCII

def test_a_byte_order_mark_on_the_first_line_is_dropped():
    job = parse_job(["\ufeffG28", "G1 X1"])
    assert [c.text for c in job.commands] == ["G28", "G1 X1"]
    assert parse_job(["\ufeff;FLAVOR:Marlin", "G28"]).commands[0].text == "G28"
    assert parse_job(["\ufeff", "G28"]).commands[0].source_line == 2


def test_a_byte_order_mark_elsewhere_is_refused():
    msg = refused(["G28", "\ufeffG1 X1"])
    assert msg.startswith("line 2 (file line 2): non-ASCII character '\\ufeff' (U+FEFF)")


def test_non_ascii_in_a_command_is_refused_naming_the_line():
    msg = refused([";start", "G28", "", "M117 \u2713 done"])
    assert msg == ("line 2 (file line 4): non-ASCII character '\u2713' (U+2713): Marlin reads "
                   "bytes and takes only ASCII in a command; remove it or move it into a ';' comment")
    assert "U+00E9" in refused(["M117 caf\u00e9"])


def test_non_ascii_in_a_comment_is_fine():
    job = parse_job(["G28 ; \u2713 homed", ";LAYER:0 \u00e9t\u00e9", "G1 X1 ;\x00"])
    assert [c.text for c in job.commands] == ["G28", "G1 X1"]


def test_replacement_characters_say_the_file_is_not_utf8():
    # a Latin-1 file read with errors="replace" (qr3d_slice.commands.common.read_text)
    lines = "M117 caf\xe9\nG28\n".encode("latin-1").decode("utf-8", errors="replace").splitlines()
    msg = refused(lines)
    assert msg.startswith("line 1 (file line 1): character U+FFFD (replacement character): "
                          "the file is not UTF-8 or ASCII text")


@pytest.mark.parametrize("ch", ["\x00", "\x01", "\x1b", "\x7f", "\x85"])
def test_control_characters_are_refused(ch):
    assert f"control character {ch!r}" in refused(["G28", f"G1{ch}X1"])


def test_a_binary_file_is_refused_not_an_internal_error():
    data = bytes(range(256)) * 8
    lines = data.decode("utf-8", errors="replace").splitlines()
    msg = refused(lines)
    assert "line 1 (file line " in msg
    assert "control character" in msg or "not UTF-8" in msg


def test_tabs_are_whitespace():
    assert parse_job(["G1\tX1\t Y2"]).commands[0].text == "G1 X1 Y2"


@pytest.mark.parametrize("text", ["M117 \u2713", "\ufeffG28\nM117 \u00e9", "G1 X1\x00\x00"])
def test_stream_refuses_before_sending(text):
    """Today: 'internal error: UnicodeEncodeError' once the port is open."""
    with pytest.raises(JobError) as ei:
        stream(text.split("\n"), "sim://", StreamOptions(), source="t.gcode", progress=False)
    assert str(ei.value).startswith("t.gcode: line ")


# ---------------------------------------------------------------- line length

def test_the_length_limit_is_the_one_the_message_states():
    assert MAX_COMMAND == MAX_LINE - FRAMING == 81
    ok = "M117 " + "x" * (MAX_COMMAND - 5)
    assert parse_job([ok]).commands[0].text == ok
    msg = refused(["G28", "M117 " + "x" * 80])          # 85 characters
    assert msg.startswith("command line 2 (file line 2) is 85 characters; a command may have at most 81:")
    assert "MAX_CMD_SIZE 96" in msg and f"at most {MAX_LINE} characters" in msg
    assert "'N<n> '" in msg and "'*<cs>'" in msg and f"up to {FRAMING}" in msg


def test_the_limit_does_not_depend_on_the_checksum():
    """82 characters whose frame at N9999999 has a one-digit checksum (93
    characters) passed before; at another line number the same command has a
    three-digit checksum, so 82 never fits every frame and is always refused."""
    base = "M117 " + "a" * 75
    chars = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-."
    text = next(t for t in (base + c + d for c in chars for d in chars)
                if checksum(f"N9999999 {t}") < 10)
    assert len(text) == 82 and len(frame(9_999_999, text)) <= MAX_LINE
    assert "is 82 characters" in refused([text])


def test_every_allowed_command_fits_every_frame():
    for c in "abcdefghijklmnopqrstuvwxyz0123456789":
        text = "M117 " + c * (MAX_COMMAND - 5)
        parse_job([text])
        assert max(len(frame(n, text)) for n in (1, 99, 12345, 9_999_999)) <= MAX_LINE
