"""Turn G-code text into the numbered command lines the link streams.

Line numbering used everywhere the user sees a number (progress, errors,
``--resume-from-line``): the *command lines* of the file, counted from 1,
after removing comments (everything from ';') and lines that are then blank.
Line 1 is the first real command of the file; ``--resume-from-line N``
starts streaming with command line N.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from .protocol import MAX_LINE, frame

_LAYER = re.compile(r";\s*LAYER\s*:\s*(-?\d+)", re.IGNORECASE)
_LAYER_COUNT = re.compile(r";\s*LAYER_COUNT\s*:\s*(\d+)", re.IGNORECASE)
_OWN_NUMBER = re.compile(r"^N\d+\s+")
_OWN_CHECKSUM = re.compile(r"\*\d*\s*$")
# M110 would renumber the firmware under the host's feet.
_M110 = re.compile(r"^M110(?!\d)", re.IGNORECASE)


@dataclass(frozen=True)
class Command:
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
        # Accept files that already carry numbers/checksums: we renumber.
        text = _OWN_NUMBER.sub("", text)
        if "*" in text:
            text = _OWN_CHECKSUM.sub("", text).rstrip()
        text = " ".join(text.split())
        if _M110.match(text):
            dropped += 1
            continue
        if "*" in text:
            raise GcodeError(f"line {src_no} of the file contains '*', which Marlin reads as a checksum: {raw.strip()!r}")
        cmd = Command(len(commands) + 1, text, src_no, layer)
        # Worst case number width: a long job with periodic polls.
        if len(frame(9_999_999, text)) > MAX_LINE:
            raise GcodeError(
                f"command line {cmd.index} (file line {src_no}) is {len(text)} characters; "
                f"Marlin takes at most {MAX_LINE} including line number and checksum")
        commands.append(cmd)
    return Job(commands, layer_count, dropped)
