"""Timestamped transcript of everything sent to and received from the printer."""
from __future__ import annotations

import time
from datetime import datetime
from typing import TextIO


class Transcript:
    """Writes '<wall clock> <seconds since start> <dir> <text>' lines.

    dir is '>' for bytes sent, '<' for lines received, '#' for host events.
    A Transcript with no file costs nothing.
    """

    def __init__(self, fh: TextIO | None = None, clock=time.monotonic):
        self.fh = fh
        self.clock = clock
        self.t0 = clock()

    @classmethod
    def open(cls, path: str | None) -> "Transcript":
        if not path:
            return cls(None)
        return cls(open(path, "a", encoding="utf-8", errors="backslashreplace", buffering=1))

    def _write(self, tag: str, text: str) -> None:
        if self.fh is None:
            return
        wall = datetime.now().isoformat(timespec="milliseconds")
        self.fh.write(f"{wall} {self.clock() - self.t0:11.6f} {tag} {text}\n")

    def sent(self, text: str) -> None:
        self._write(">", text)

    def received(self, text: str) -> None:
        self._write("<", text)

    def event(self, text: str) -> None:
        self._write("#", text)

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None
