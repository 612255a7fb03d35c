"""pyserial URL handler ``sim://``: a simulated Marlin printer.

    serial.serial_for_url("sim://?seed=3&speed=1000&baud=250000&corrupt=0.01")

pyserial imports ``<package>.protocol_<scheme>`` for every package in
``serial.protocol_handler_packages``; importing :mod:`printer` appends
"printer", so this module answers ``sim://`` everywhere a real port works.

URL parameters (all optional):
    seed, speed, baud, corrupt, drop_ok, noise, disconnect_after, drop_after,
    drop_reset (0/1), reset_after, halt_after, runaway_after, hang_after,
    advanced_ok (0/1), dup_tolerant (0/1), txblock (0/1), emergency_parser (0/1),
    dtr_reset (0/1), boot (seconds), name (registry key: ``printer.protocol_sim.REGISTRY``).

Opening a ``name`` that is already in the registry reaches *that* board
again, with its settings (the new URL's other parameters are ignored): it
kept running while its port was closed or gone, and it resets on the new
opening only with ``dtr_reset=1``.  A new name is a new board, booting.

A background thread runs the firmware model (sim.py).  Two wires carry the
bytes: host->firmware bytes arrive one by one at the emulated byte rate
(baud/10 per second), which is what lets an RX drain cut a line in half;
firmware->host bytes arrive a line at a time (as a USB-serial bridge
delivers them) once the line's last byte is through.  Corruption is applied
on the host->firmware wire, one flipped bit in a random byte of a line.
"""
from __future__ import annotations

import random
import threading
import time
import urllib.parse
from collections import deque

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from .sim import Firmware, SimConfig

REGISTRY: dict[str, Firmware] = {}
_registry_lock = threading.Lock()

_INT = {"seed", "baud", "disconnect_after", "drop_after", "reset_after", "halt_after",
        "runaway_after", "hang_after"}
_FLOAT = {"speed", "corrupt", "drop_ok", "noise", "boot"}
_BOOL = {"advanced_ok", "dup_tolerant", "txblock", "drop_reset", "dtr_reset", "emergency_parser"}


def parse_url(url: str) -> SimConfig:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "sim":
        raise SerialException(f"expected a sim:// URL, got {url!r}")
    cfg = SimConfig()
    if parts.netloc:
        cfg.name = parts.netloc
    for key, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
        v = values[-1]
        try:
            if key in _INT:
                setattr(cfg, key, int(v))
            elif key in _FLOAT:
                setattr(cfg, key, float(v))
            elif key in _BOOL:
                setattr(cfg, key, v.lower() not in ("0", "false", "no", ""))
            elif key == "name":
                cfg.name = v
            else:
                raise ValueError(f"unknown option {key!r}")
        except ValueError as e:
            raise SerialException(f"bad sim:// URL {url!r}: {e}") from None
    if cfg.speed <= 0:
        raise SerialException("sim:// speed must be > 0")
    return cfg


class _Wire:
    """Bytes in transit at a fixed byte rate.

    per_byte: each byte arrives on its own (start + (i+1) * dt); otherwise a
    chunk arrives whole when its last byte is through.
    """

    def __init__(self, baud: int, per_byte: bool):
        self.dt = 10.0 / baud if baud else 0.0
        self.per_byte = per_byte
        self.chunks: deque[list] = deque()    # [start, data, consumed]
        self.free_at = 0.0

    def push(self, now: float, data: bytes) -> float:
        start = max(now, self.free_at)
        end = start + len(data) * self.dt
        self.free_at = end
        if data:
            self.chunks.append([start, data, 0])
        return end

    def _arrived(self, chunk, now: float) -> int:
        start, data, _ = chunk
        if self.dt == 0:
            return len(data)
        if not self.per_byte:
            return len(data) if now >= start + len(data) * self.dt else 0
        # the epsilon absorbs float error: event times come from start + k * dt
        return max(0, min(len(data), int((now - start) / self.dt + 1e-6)))

    def available(self, now: float) -> int:
        total = 0
        for ch in self.chunks:
            a = self._arrived(ch, now) - ch[2]
            if a <= 0:
                break
            total += a
            if ch[2] + a < len(ch[1]):
                break
        return total

    def take(self, now: float, limit: int | None = None) -> bytes:
        out = bytearray()
        while self.chunks and (limit is None or len(out) < limit):
            ch = self.chunks[0]
            a = self._arrived(ch, now) - ch[2]
            if a <= 0:
                break
            if limit is not None:
                a = min(a, limit - len(out))
            out += ch[1][ch[2]:ch[2] + a]
            ch[2] += a
            if ch[2] >= len(ch[1]):
                self.chunks.popleft()
            else:
                break
        return bytes(out)

    def next_arrival(self) -> float | None:
        if not self.chunks:
            return None
        start, data, used = self.chunks[0]
        if self.per_byte:
            return start + (used + 1) * self.dt
        return start + len(data) * self.dt

    def next_newline(self) -> float | None:
        """When the next b'\\n' not yet consumed arrives."""
        for start, data, used in self.chunks:
            k = data.find(b"\n", used)
            if k >= 0:
                return start + (k + 1) * self.dt
        return None

    def empty(self) -> bool:
        return not self.chunks


class Serial(SerialBase):
    """Simulated Marlin printer behind pyserial's API."""

    def open(self):
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        cfg = parse_url(self.portstr)
        with _registry_lock:
            board = REGISTRY.get(cfg.name) if cfg.name else None
        if board is not None:
            cfg = board.cfg                  # the same board, its own settings
            if board.port is not None and board.port is not self and board.port.is_open:
                board.port.close()           # a new opening takes the board over
        self.cfg = cfg
        self._cond = threading.Condition()
        self._stop = False
        self._rng = random.Random(self.cfg.seed * 104729 + 3 + (board.session + 1 if board else 0))
        self._line_start = True
        self._to_fw = _Wire(self.cfg.baud, per_byte=True)
        self._to_host = _Wire(self.cfg.baud, per_byte=False)
        now = time.monotonic()
        self._t = now                        # the firmware's clock (event time)
        if board is not None:
            board.attach(self._fw_output, now)
            self.firmware = board
        else:
            self.firmware = Firmware(self.cfg, self._fw_output, now)
        self.firmware.port = self
        if self.cfg.name:
            with _registry_lock:
                REGISTRY[self.cfg.name] = self.firmware
        self._thread = threading.Thread(target=self._run, name="sim-marlin", daemon=True)
        self.is_open = True
        self._thread.start()

    def close(self):
        if getattr(self, "_thread", None) is not None:
            with self._cond:
                self._stop = True
                self._cond.notify_all()
            self._thread.join(timeout=5)
            self._thread = None
        self.is_open = False

    # pyserial plumbing: nothing to configure on a simulated line
    def _reconfigure_port(self, *args, **kwargs):
        pass

    def _update_dtr_state(self):
        pass

    def _update_rts_state(self):
        pass

    def _update_break_state(self):
        pass

    def from_url(self, url):
        return parse_url(url)

    # ----------------------------------------------------------- firmware side
    def _fw_output(self, data: bytes) -> float:
        end = self._to_host.push(self._t, data)
        self._cond.notify_all()
        return end

    def _run(self):
        """Discrete-event loop in real time.

        The firmware acts at event times (a newline arriving, a move ending,
        printing done), not at the moment this thread happens to wake: on a
        loaded machine the thread may wake late, and a real firmware would
        not have been late.  It catches up event by event, stamping its
        output with each event's time.
        """
        fw = self.firmware
        with self._cond:
            wake = self._poll(time.monotonic())  # the firmware's own next event
            while not self._stop:
                now = time.monotonic()
                due = wake
                if fw.wants_input():
                    nl = self._to_fw.next_newline()
                    if nl is not None:
                        nl = max(nl, fw.busy_until)      # still printing: reads after
                        if due is None or nl < due:
                            due = nl
                if due is not None and due <= now:
                    wake = self._poll(due)
                    continue
                if not fw.wants_input():
                    # not reading: bytes pile up in (and may overflow) the RX ring
                    fw.receive(self._to_fw.take(max(now, self._t)))
                if fw.vanish_at is not None:
                    due = now + 0.05 if due is None else min(due, now + 0.05)
                # woken early by write(): new bytes, so look again
                self._cond.wait(None if due is None else due - now)

    def _poll(self, t: float):
        """Let the firmware act at time t (monotonic); its next wake-up time."""
        self._t = max(self._t, t)
        fw = self.firmware
        fw.receive(self._to_fw.take(self._t))
        return fw.run(self._t)

    # --------------------------------------------------------------- host side
    def _check(self):
        if not self.is_open:
            raise PortNotOpenError()
        fw = self.firmware
        if fw.vanish_at is not None:
            now = time.monotonic()
            # The port disappears once the host has read the last ok, or 1 s later.
            if now >= fw.vanish_at and (self._to_host.empty() or now >= fw.vanish_at + 1.0):
                raise SerialException("device reports readiness to read but returned no data "
                                      "(device disconnected or multiple access on port?)")

    def _corrupt(self, data: bytes) -> bytes:
        """Flip one bit in a random byte of each line chosen with P = corrupt."""
        p = self.cfg.corrupt
        if not p:
            return data
        out = bytearray()
        start = 0
        while start < len(data):
            end = data.find(b"\n", start)
            end = len(data) if end < 0 else end + 1
            line = bytearray(data[start:end])
            if self._rng.random() < p:
                i = self._rng.randrange(len(line))
                line[i] ^= 1 << self._rng.randrange(8)
            out += line
            start = end
        return bytes(out)

    def write(self, data):
        with self._cond:
            self._check()
            data = bytes(data)
            self._to_fw.push(time.monotonic(), self._corrupt(data))
            self._cond.notify_all()
        return len(data)

    def read(self, size=1):
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        out = bytearray()
        with self._cond:
            while True:
                try:
                    self._check()
                except SerialException:
                    if out:
                        break               # hand over what was read; raise next time
                    raise
                now = time.monotonic()
                out += self._to_host.take(now, size - len(out))
                if len(out) >= size or self._timeout == 0:
                    break
                if deadline is not None and now >= deadline:
                    break
                t = self._to_host.next_arrival()
                if deadline is not None:
                    t = deadline if t is None else min(t, deadline)
                if self.firmware.vanish_at is not None:
                    t = now + 0.05 if t is None else min(t, now + 0.05)
                self._cond.wait(None if t is None else max(0.0, t - now))
        return bytes(out)

    @property
    def in_waiting(self):
        with self._cond:
            self._check()
            return self._to_host.available(time.monotonic())

    @property
    def out_waiting(self):
        return 0

    def reset_input_buffer(self):
        with self._cond:
            self._check()
            self._to_host.take(time.monotonic())

    def reset_output_buffer(self):
        pass

    def flush(self):
        pass

    def cancel_read(self):
        with self._cond:
            self._cond.notify_all()
