"""qr3d printer host: stream G-code to Marlin over pyserial.

    from printer import stream, StreamOptions
    report = stream(lines, "/dev/ttyACM0", StreamOptions(baud=115200))

``stream`` raises the errors of printer.errors (JobError, PortError,
JobFailed, StreamInterrupted; all StreamError).  Importing this package
registers the ``sim://`` URL handler with pyserial, so a simulated Marlin
printer opens through ``serial.serial_for_url`` exactly like a real port.
"""
from . import registration  # noqa: F401  (side effect: sim:// handler)
from .errors import JobError, JobFailed, PortError, StreamError, StreamInterrupted
from .host import StreamOptions, StreamReport, stream

__all__ = ["stream", "StreamOptions", "StreamReport",
           "StreamError", "JobError", "PortError", "JobFailed", "StreamInterrupted"]
