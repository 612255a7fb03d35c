"""Job progress on stderr: one updating line on a terminal, occasional lines otherwise."""
from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass, field
from typing import TextIO

from .gcode import Job
from .link import Listener
from .protocol import format_temps


def hms(seconds: float | None) -> str:
    if seconds is None:
        return "--:--:--"
    s = int(max(0, seconds))
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


@dataclass
class Progress(Listener):
    job: Job
    start: int = 0                     # 0-based index of the first line streamed
    stream: TextIO = field(default_factory=lambda: sys.stderr)
    tty: bool | None = None
    clock: object = time.monotonic
    tty_interval: float = 0.1          # seconds between redraws on a terminal
    log_interval: float = 30.0         # seconds between lines when not a terminal

    def __post_init__(self):
        if self.tty is None:
            try:
                self.tty = self.stream.isatty()
            except (AttributeError, ValueError):
                self.tty = False
        self.t0 = self.clock()
        self.done = 0                  # lines confirmed in this run
        self.last_index = self.start   # 0-based index of the last confirmed line
        self.layer: int | None = None
        # Cura numbers raft layers below 0 (;LAYER:-3 .. -1) and counts them in LAYER_COUNT
        self.raft = -min([c.layer for c in self.job.commands if c.layer is not None] + [0])
        self.temps: dict = {}
        self._drawn = 0.0
        self._logged = self.t0
        self._visible = False

    # ------------------------------------------------------------ listener
    def on_line_done(self, job_index: int) -> None:
        self.done += 1
        self.last_index = max(self.last_index, job_index)
        layer = self.job.commands[job_index].layer
        if layer is not None:
            self.layer = layer
        self._tick()

    def on_temps(self, temps: dict) -> None:
        self.temps = temps
        self._tick()

    def on_note(self, text: str) -> None:
        self.clear()
        self.stream.write(f"qr3d: {text}\n")
        self.stream.flush()
        self._tick(force=True)

    # ------------------------------------------------------------- drawing
    def line(self, width: int = 100) -> str:
        """The status text (pure: a function of the counters and the clock)."""
        total = len(self.job)
        count = self.start + self.done
        frac = count / total if total else 1.0
        elapsed = self.clock() - self.t0
        eta = None
        if self.done and elapsed > 2.0 and self.done >= 0.005 * (total - self.start):
            eta = elapsed * (total - count) / self.done
        layer = ""
        if self.layer is not None and self.layer < 0:
            layer = f"  raft {self.layer + self.raft + 1}/{self.raft}"
        elif self.layer is not None:
            layers = self.job.layer_count - self.raft if self.job.layer_count else None
            layer = f"  layer {self.layer + 1}" + (f"/{layers}" if layers and layers > 0 else "")
        temps = f"  {format_temps(self.temps)}" if self.temps else ""
        text = (f"{frac * 100:5.1f}%  {count}/{total}{layer}  {hms(elapsed)} eta {hms(eta)}{temps}")
        bar = width - len(text) - 3
        if bar >= 10:
            bar = min(bar, 30)
            full = int(round(frac * bar))
            text = "[" + "#" * full + "-" * (bar - full) + "] " + text
        return text[:width]

    def _tick(self, force: bool = False) -> None:
        now = self.clock()
        if self.tty:
            if force or now - self._drawn >= self.tty_interval:
                width = max(40, shutil.get_terminal_size((100, 24)).columns - 1)
                self.stream.write("\r" + self.line(width) + "\x1b[K")
                self.stream.flush()
                self._drawn = now
                self._visible = True
        elif now - self._logged >= self.log_interval:
            self.stream.write("qr3d: " + self.line(200).split("] ", 1)[-1] + "\n")
            self.stream.flush()
            self._logged = now

    def clear(self) -> None:
        if self.tty and self._visible:
            self.stream.write("\r\x1b[K")
            self._visible = False

    def finish(self) -> None:
        """Final state of the line, then a newline (terminal only)."""
        if self.tty:
            self._tick(force=True)
            self.stream.write("\n")
            self.stream.flush()
            self._visible = False
