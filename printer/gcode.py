"""Turn G-code text into the numbered command lines the link streams.

Line numbering used everywhere the user sees a number (progress, errors,
``--resume-from-line``): the *command lines* of the file, counted from 1,
after removing comments (everything from ';') and lines that are then blank.
Line 1 is the first real command of the file; ``--resume-from-line N``
starts streaming with command line N.

What a command may contain: printable ASCII (and tabs).  Marlin reads bytes
and the host frames and checksums the text byte for byte, so a character
outside ASCII has no meaning to the firmware; a control character (NUL, ...)
means the file is not text.  Comments may hold anything: they are never sent.
A byte order mark (U+FEFF, written by some Windows editors) at the start of
the first line is dropped.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NamedTuple

from .protocol import MAX_LINE

_LAYER = re.compile(r";\s*LAYER\s*:\s*(-?\d+)", re.IGNORECASE)
_LAYER_COUNT = re.compile(r";\s*LAYER_COUNT\s*:\s*(\d+)", re.IGNORECASE)
_OWN_NUMBER = re.compile(r"^N\d+\s+")
_OWN_CHECKSUM = re.compile(r"\*\d*\s*$")
# M110 would renumber the firmware under the host's feet.
_M110 = re.compile(r"^M110(?!\d)", re.IGNORECASE)

# The host frames every command as "N<n> <command>*<checksum>" (protocol.frame);
# the widest frame it adds is "N9999999 " (a long job with periodic polls) and
# "*255", so a command may have MAX_LINE minus those 13 characters.
FRAMING = len("N9999999 ") + len("*255")
MAX_COMMAND = MAX_LINE - FRAMING
_BOM = "\ufeff"


class Command(NamedTuple):
    """One command line (immutable; a tuple because a job holds hundreds of
    thousands and a frozen dataclass costs four times as much to build)."""
    index: int        # 1-based command line number (see module doc)
    text: str         # as sent, without line number or checksum
    source_line: int  # 1-based line in the original file
    layer: int | None


@dataclass
class Job:
    commands: list[Command]
    layer_count: int | None = None
    dropped: int = 0  # M110 lines removed

    def __len__(self) -> int:
        return len(self.commands)


class GcodeError(ValueError):
    pass


def parse_job(lines: list[str]) -> Job:
    commands: list[Command] = []
    layer: int | None = None
    layer_count: int | None = None
    dropped = 0
    for src_no, raw in enumerate(lines, 1):
        if src_no == 1 and raw.startswith(_BOM):
            raw = raw[1:]
        semi = raw.find(";")
        if semi >= 0:
            comment = raw[semi:]
            m = _LAYER.match(comment)
            if m:
                layer = int(m.group(1))
            m = _LAYER_COUNT.match(comment)
            if m:
                layer_count = int(m.group(1))
            raw = raw[:semi]
        text = raw.strip()
        if not text:
            continue
        if not (text.isascii() and text.isprintable()):
            bad = _bad_character(text)
            if bad:
                raise GcodeError(f"line {len(commands) + 1} (file line {src_no}): {bad}")
        # Accept files that already carry numbers/checksums: we renumber.
        # (Each rule first asks the cheap question that rules it out.)
        if text[0] == "N":
            text = _OWN_NUMBER.sub("", text)
        if "*" in text:
            text = _OWN_CHECKSUM.sub("", text).rstrip()
        if "  " in text or "\t" in text:      # printable ASCII: its only spaces
            text = " ".join(text.split())
        if text[:1] in "Mm" and _M110.match(text):
            dropped += 1
            continue
        if "*" in text:
            raise GcodeError(f"line {src_no} of the file contains '*', which Marlin reads as a checksum: {raw.strip()!r}")
        if len(text) > MAX_COMMAND:
            raise GcodeError(
                f"command line {len(commands) + 1} (file line {src_no}) is {len(text)} characters; "
                f"a command may have at most {MAX_COMMAND}: Marlin's command buffer (MAX_CMD_SIZE 96) "
                f"holds a line of at most {MAX_LINE} characters, and the host's line number 'N<n> ' "
                f"and checksum '*<cs>' take up to {FRAMING} of them")
        commands.append(Command(len(commands) + 1, text, src_no, layer))
    return Job(commands, layer_count, dropped)


def _bad_character(text: str) -> str:
    """What is wrong with the first character of ``text`` Marlin cannot take ('' if none)."""
    for ch in text:
        if ch == "\t" or " " <= ch <= "~":
            continue
        code = f"U+{ord(ch):04X}"
        if ch == "\ufffd":
            return (f"character {code} (replacement character): the file is not UTF-8 or ASCII text "
                    "(a byte that is not UTF-8, e.g. Latin-1 text or a binary file, was replaced "
                    "when it was read)")
        if ch < " " or "\x7f" <= ch <= "\x9f":
            return (f"control character {ch!r} ({code}): this is not G-code text "
                    "(a binary file?)")
        return (f"non-ASCII character {ch!r} ({code}): Marlin reads bytes and takes only ASCII "
                "in a command; remove it or move it into a ';' comment")
    return ""
