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
from .link import HEAT_WAITS, READ_SLICE, Link, LinkError, Listener, PrinterReset
from .log import Transcript
from .progress import Progress
from .resume import plan_resume
from .safety import MachineLimits, check_job

BOOT_WAIT = 3.0      # seconds of silence that mean a board did not reset when opened


@dataclass(frozen=True)
class StreamOptions:
    baud: int = 250000          # the Zortrax M200's Marlin build
    fast: bool = False          # two lines in flight (docs/printer.md: fast mode's limits)
    resume_from_line: int = 1   # first command line to send (1-based, comments removed)
    log: str | None = None      # append a timestamped transcript here
    timeout: float = 10.0       # the most silence before the host re-synchronises (a lost ok
                                # is found sooner, from what the printer holds)
    z_unmoved: bool = False     # resuming after a reset: the user confirms head and bed did
                                # not move, so Z may be set to the last height (docs: Resuming)
    limits: MachineLimits | None = None   # every command is checked against these first


@dataclass(frozen=True)
class StreamReport:
    lines_sent: int             # job command lines sent in this run (from resume_from_line)
    seconds: float              # wall time, handshake included
    resends: int                # Resend requests the firmware made
    recoveries: int             # re-synchronisations the host ran
    anomalies: tuple[str, ...]  # what the link could not guarantee (fast mode); warnings
    board_reset: bool | None = None     # the board had reset when the host connected
    resumed_from: int | None = None     # a resumed run: the line it started with (after the
                                        # lines a board that did not reset already had)
    skipped: int = 0                    # lines from resume_from_line on the board already had
    preamble: tuple[str, ...] = ()      # host lines sent before the job's (re-heat, re-home)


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


def _where(link: Link | None, job: Job, planner_lost: bool = True) -> tuple[str, int | None]:
    """Where the job stands, for error messages, and the line to resume from.

    ``planner_lost``: the board may reset before it runs what it holds (any
    failure but Ctrl-C, after which it runs on), so the advised line is the
    first one that may not have run then; a resumed run that finds the board
    still running skips what it had."""
    if link is None or link.job is None:
        return "", None                # stopped before streaming began
    total = len(job)
    done = link.last_done_line()
    parts = [f"last acknowledged line: {done} of {total}"]
    if done:
        parts[0] += f" (file line {job.commands[done - 1].source_line})"
    resume = link.resume_point(planner_lost)
    if resume <= done:
        span = f"{resume}" if resume == done else f"{resume}-{done}"
        parts.append(f"line{'s' if resume < done else ''} {span} may not have run yet (the "
                     "printer's planner held them): lost if the board resets")
    flight = [n for n in link.unconfirmed() if n > done]
    if flight:
        span = f"{flight[0]}" if len(flight) == 1 else f"{flight[0]}-{flight[-1]}"
        parts.append(f"line{'s' if len(flight) > 1 else ''} {span} in flight, fate unknown")
    if resume > total:
        return "; ".join(parts), None
    advice = f"resume with --resume-from-line {resume}"
    if resume <= done or flight:
        advice += (" (on reconnecting the host asks the printer: if it did not reset it "
                   "continues after the last line the printer took)")
    parts.append(advice)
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
    if options.limits is not None:          # before the port is even opened
        check_job(job, options.limits, source=source, start=start)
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
        board = link.connect(boot_wait=BOOT_WAIT)
        first, preamble, skipped, state = start, (), 0, None
        if start > 1:
            # the board's own line counter says what it took if it did not reset
            temps = {} if board.reset else link.query_temps()
            try:
                plan = plan_resume(job, start, board, temps, options.z_unmoved)
            except JobError:
                link.restore_counter()
                raise
            transcript.event(plan.note + (f"; preamble: {list(plan.preamble)}" if plan.preamble else ""))
            shown.on_note(plan.note)
            first, preamble, skipped, state = plan.first, plan.preamble, plan.skipped, plan.state
            shown.start = min(first, len(job)) - 1
        stats = link.stream(job, first - 1, preamble=preamble, state=state)
        shown.finish()
        return StreamReport(max(0, len(job) - first + 1), time.monotonic() - t0, stats.resends,
                            stats.recoveries, tuple(stats.anomalies), board_reset=board.reset,
                            resumed_from=first if start > 1 else None, skipped=skipped,
                            preamble=tuple(preamble))
    except KeyboardInterrupt:
        # said at once: the shutdown below can take seconds on a busy printer
        shown.on_note("interrupted: stopped sending; turning heaters, fan and motors off")
        confirmed, note = False, ""
        if link is not None:
            busy = link.busy_with()
            try:
                confirmed = link.shutdown()
            except (LinkError, KeyboardInterrupt):
                pass
            if not confirmed and busy and busy.split()[0].upper() in HEAT_WAITS:
                note = (f"it is in a heating wait ({busy}) and reads no commands until that ends: "
                        "its firmware seems to lack EMERGENCY_PARSER, which ends the wait at M108; "
                        "the heaters go off only once the wait is over")
        shown.clear()                  # the caller's messages go on a line of their own
        raise StreamInterrupted(*_where(link, job, planner_lost=False), heaters_confirmed=confirmed,
                                board_reset=False, note=note) from None
    except JobError:
        shown.clear()                  # a resume that cannot be done: nothing of the job was sent
        raise
    except LinkError as e:
        shown.clear()
        transcript.event(f"failed: {e}")
        raise JobFailed(str(e), *_where(link, job),
                        board_reset=True if isinstance(e, PrinterReset) else None) from None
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
