"""The printer host as a library: ``stream(lines, port, options)`` -> StreamReport.

Parses the job, checks the options, opens the transcript and the port,
streams, and closes everything again.  Failures are raised as the errors of
printer.errors; nothing here prints except the progress line (and its notes)
on stderr, which ``progress=False`` turns off.  Mapping the errors to
messages and exit statuses is the caller's business (printer/cli.py).
"""
from __future__ import annotations

import errno
import time
import traceback
from dataclasses import dataclass
from typing import Sequence

import serial

from . import registration  # noqa: F401  (sim:// handler)
from .errors import JobError, JobFailed, PortError, StreamInterrupted
from .gcode import GcodeError, Job, parse_job
from .link import READ_SLICE, Link, LinkError, Listener
from .log import Transcript
from .progress import Progress


@dataclass(frozen=True)
class StreamOptions:
    baud: int = 250000          # the Zortrax M200's Marlin build
    fast: bool = False          # two lines in flight (docs/printer.md: fast mode's limits)
    resume_from_line: int = 1   # first command line to send (1-based, comments removed)
    log: str | None = None      # append a timestamped transcript here
    timeout: float = 10.0       # seconds of silence before the host re-synchronises


@dataclass(frozen=True)
class StreamReport:
    lines_sent: int             # job command lines sent in this run (from resume_from_line)
    seconds: float              # wall time, handshake included
    resends: int                # Resend requests the firmware made
    recoveries: int             # re-synchronisations the host ran
    anomalies: tuple[str, ...]  # what the link could not guarantee (fast mode); warnings


class _Quiet(Listener):
    """The listener for progress=False: shows nothing."""

    def clear(self) -> None: ...

    def finish(self) -> None: ...


def describe_open_error(port: str, e: BaseException) -> str:
    code = getattr(e, "errno", None)
    text = str(e)
    if code == errno.ENOENT or "No such file" in text or "FileNotFoundError" in text:
        hint = ""
        try:
            from serial.tools import list_ports
            found = sorted(p.device for p in list_ports.comports())
            hint = f" (ports found: {', '.join(found)})" if found else " (no serial ports found)"
        except Exception:     # listing is a courtesy only
            pass
        return f"cannot open {port}: no such port{hint}"
    if code in (errno.EACCES, errno.EPERM) or "Permission denied" in text:
        return f"cannot open {port}: permission denied (on Linux: add yourself to the 'dialout' group)"
    if code in (errno.EBUSY, errno.EAGAIN) or "busy" in text.lower() or "exclusively lock" in text:
        return f"cannot open {port}: the port is busy (is another program using the printer?)"
    return f"cannot open {port}: {text}"


def open_port(port: str, baud: int, write_timeout: float):
    """A pyserial port for a device path or URL; PortError with a clear message."""
    try:
        if "://" in port:
            return serial.serial_for_url(port, baudrate=baud, timeout=READ_SLICE,
                                         write_timeout=write_timeout)
        return serial.Serial(port, baudrate=baud, timeout=READ_SLICE, write_timeout=write_timeout,
                             exclusive=True)
    except (serial.SerialException, OSError, ValueError) as e:
        raise PortError(describe_open_error(port, e)) from None


def _where(link: Link | None, job: Job) -> tuple[str, int | None]:
    """Where the job stands, for error messages, and the line to resume from."""
    if link is None or link.job is None:
        return "", None                # stopped before streaming began
    total = len(job)
    done = link.last_done_line()
    parts = [f"last acknowledged line: {done} of {total}"]
    if done:
        parts[0] += f" (file line {job.commands[done - 1].source_line})"
    flight = [n for n in link.unconfirmed() if n > done]
    if flight:
        span = f"{flight[0]}" if len(flight) == 1 else f"{flight[0]}-{flight[-1]}"
        parts.append(f"line{'s' if len(flight) > 1 else ''} {span} in flight, fate unknown")
    resume = None
    if done < total:
        resume = max(done + 1, link.start_index + 1)
        parts.append(f"resume with --resume-from-line {resume}")
    return "; ".join(parts), resume


def _checked_job(lines: Sequence[str], options: StreamOptions, source: str) -> Job:
    try:
        job = parse_job(lines)
    except GcodeError as e:
        raise JobError(f"{source}: {e}") from None
    if not job.commands:
        raise JobError(f"{source}: no G-code commands to send")
    start = options.resume_from_line
    if not 1 <= start <= len(job):
        raise JobError(f"--resume-from-line {start}: {source} has command lines 1-{len(job)}")
    if not options.timeout > 0:
        raise JobError("--timeout must be positive")
    return job


def stream(lines: Sequence[str], port: str, options: StreamOptions = StreamOptions(), *,
           source: str = "<gcode>", progress: bool = True) -> StreamReport:
    """Send the G-code ``lines`` to the printer at ``port`` (device path or pyserial URL).

    Returns once the firmware took every line.  Raises JobError/PortError
    (nothing sent), JobFailed (stopped part-way), StreamInterrupted (Ctrl-C,
    after turning heaters, fan and motors off).  ``source`` names the job in
    messages; ``progress`` shows the progress line on stderr.
    """
    job = _checked_job(lines, options, source)
    start = options.resume_from_line
    try:
        transcript = Transcript.open(options.log)
    except OSError as e:
        raise JobError(f"cannot write the log {options.log}: {e.strerror or e}") from None
    try:
        ser = open_port(port, options.baud, write_timeout=options.timeout)
    except PortError:
        transcript.close()
        raise
    transcript.event(f"qr3d stream {source} to {port} at {options.baud} baud, "
                     f"{'fast' if options.fast else 'safe'} mode, lines {start}-{len(job)}")
    shown = Progress(job, start - 1) if progress else _Quiet()
    link = None
    t0 = time.monotonic()
    try:
        link = Link(ser, fast=options.fast, timeout=options.timeout, transcript=transcript,
                    listener=shown)
        if start > 1:
            shown.on_note(f"resuming at line {start} of {len(job)} (file line "
                          f"{job.commands[start - 1].source_line}); after a reconnect the board "
                          "has reset: heaters, homing and position are your G-code's business")
        link.connect()
        stats = link.stream(job, start - 1)
        shown.finish()
        return StreamReport(len(job) - start + 1, time.monotonic() - t0, stats.resends,
                            stats.recoveries, tuple(stats.anomalies))
    except KeyboardInterrupt:
        # said at once: the shutdown below can take seconds on a busy printer
        shown.on_note("interrupted: stopped sending; turning heaters, fan and motors off")
        confirmed = False
        if link is not None:
            try:
                confirmed = link.shutdown()
            except (LinkError, KeyboardInterrupt):
                pass
        shown.clear()                  # the caller's messages go on a line of their own
        raise StreamInterrupted(*_where(link, job), heaters_confirmed=confirmed) from None
    except LinkError as e:
        shown.clear()
        transcript.event(f"failed: {e}")
        raise JobFailed(str(e), *_where(link, job)) from None
    except Exception as e:            # a bug in the link: still a failed job, not a traceback
        shown.clear()
        transcript.event("internal error:\n" + traceback.format_exc())
        raise JobFailed(f"internal error ({type(e).__name__}: {e})", *_where(link, job)) from None
    finally:
        try:
            ser.close()
        except Exception:
            pass
        transcript.close()


__all__ = ["StreamOptions", "StreamReport", "stream", "open_port", "describe_open_error"]
