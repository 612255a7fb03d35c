"""Command-line glue: argparse options and ``run_stream`` for ``qr3d`` and ``python -m printer``.

Exit status: 0 printed, 1 the job failed (printer halted, disconnected,
stopped answering), 2 nothing was sent (bad port, bad G-code, bad options),
130 stopped with Ctrl-C.  Every failure is one ``qr3d: error: ...`` line.
"""
from __future__ import annotations

import argparse
import errno
import sys
import time
import traceback

import serial

from . import registration  # noqa: F401  (sim:// handler)
from .gcode import GcodeError, Job, parse_job
from .link import READ_SLICE, Link, LinkError, PortLost
from .log import Transcript
from .progress import Progress, hms

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class PortError(Exception):
    pass


def add_stream_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("printer connection")
    g.add_argument("--port", required=True,
                   help="serial device (/dev/ttyACM0, COM3) or pyserial URL; "
                        "sim://?speed=100 is a simulated Marlin printer")
    g.add_argument("--baud", type=int, default=None,
                   help="baud rate (default: the printer profile's, 250000 for the Zortrax M200)")
    g.add_argument("--fast", action="store_true",
                   help="keep two lines in flight (faster on slow links; see docs/printer.md "
                        "for what it cannot guarantee under line noise)")
    g.add_argument("--resume-from-line", type=int, default=1, metavar="N",
                   help="start with G-code command line N (lines counted from 1 after removing "
                        "comments and blank lines, as in the error messages)")
    g.add_argument("--log", metavar="FILE", help="append a timestamped transcript of the link to FILE")
    g.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds of silence before the host re-synchronises (default 10)")


def _error(msg: str) -> None:
    print(f"qr3d: error: {msg}", file=sys.stderr)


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


def _where(link: Link, job: Job) -> str:
    """Where the job stands, for error messages: the line to resume from."""
    total = len(job)
    done = link.last_done_line()
    parts = [f"last acknowledged line: {done} of {total}"]
    if done:
        parts[0] += f" (file line {job.commands[done - 1].source_line})"
    flight = [n for n in link.unconfirmed() if n > done]
    if flight:
        span = f"{flight[0]}" if len(flight) == 1 else f"{flight[0]}-{flight[-1]}"
        parts.append(f"line{'s' if len(flight) > 1 else ''} {span} in flight, fate unknown")
    if done < total:
        parts.append(f"resume with --resume-from-line {max(done + 1, link.start_index + 1)}")
    return "; ".join(parts)


def run_stream(gcode_lines: list[str], args, *, default_baud: int, source: str) -> int:
    """Stream ``gcode_lines`` to the printer described by ``args``; the exit status."""
    try:
        job = parse_job(gcode_lines)
    except GcodeError as e:
        _error(f"{source}: {e}")
        return EXIT_USAGE
    if not job.commands:
        _error(f"{source}: no G-code commands to send")
        return EXIT_USAGE
    start = getattr(args, "resume_from_line", 1) or 1
    if not 1 <= start <= len(job):
        _error(f"--resume-from-line {start}: {source} has command lines 1-{len(job)}")
        return EXIT_USAGE
    timeout = getattr(args, "timeout", 10.0) or 10.0
    if timeout <= 0:
        _error("--timeout must be positive")
        return EXIT_USAGE
    baud = args.baud or default_baud
    try:
        transcript = Transcript.open(getattr(args, "log", None))
    except OSError as e:
        _error(f"cannot write the log {args.log}: {e.strerror or e}")
        return EXIT_USAGE
    try:
        port = open_port(args.port, baud, write_timeout=timeout)
    except PortError as e:
        _error(str(e))
        transcript.close()
        return EXIT_USAGE
    transcript.event(f"qr3d stream {source} to {args.port} at {baud} baud, "
                     f"{'fast' if args.fast else 'safe'} mode, lines {start}-{len(job)}")
    progress = Progress(job, start - 1)
    link = None
    t0 = time.monotonic()
    try:
        link = Link(port, fast=bool(args.fast), timeout=timeout, transcript=transcript, listener=progress)
        if start > 1:
            progress.on_note(f"resuming at line {start} of {len(job)} (file line "
                             f"{job.commands[start - 1].source_line}); after a reconnect the board "
                             "has reset: heaters, homing and position are your G-code's business")
        link.connect()
        stats = link.stream(job, start - 1)
        progress.finish()
        extra = ""
        if stats.resends or stats.recoveries:
            extra = f"; {stats.resends} resend request(s), {stats.recoveries} re-synchronisation(s)"
        print(f"qr3d: sent {len(job) - start + 1} lines from {source} in {hms(time.monotonic() - t0)}{extra}",
              file=sys.stderr)
        for a in stats.anomalies:
            print(f"qr3d: warning: {a}", file=sys.stderr)
        return EXIT_OK
    except KeyboardInterrupt:
        progress.clear()
        print("qr3d: interrupted: stopped sending; turning heaters, fan and motors off", file=sys.stderr)
        acked = False
        if link is not None:
            try:
                acked = link.shutdown()
            except (LinkError, KeyboardInterrupt):
                pass
        if not acked:
            print("qr3d: warning: the printer did not confirm heaters off; check it", file=sys.stderr)
        if link is not None and link.job is not None:
            print(f"qr3d: {_where(link, job)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except LinkError as e:
        progress.clear()
        where = f"; {_where(link, job)}" if link is not None and link.job is not None else ""
        _error(f"{e}{where}")
        transcript.event(f"failed: {e}")
        return EXIT_FAILED
    except Exception as e:            # never a traceback at the user
        progress.clear()
        transcript.event("internal error:\n" + traceback.format_exc())
        where = f"; {_where(link, job)}" if link is not None and link.job is not None else ""
        _error(f"internal error ({type(e).__name__}: {e}){where}")
        return EXIT_FAILED
    finally:
        try:
            port.close()
        except Exception:
            pass
        transcript.close()


__all__ = ["add_stream_arguments", "run_stream", "open_port", "PortLost"]
