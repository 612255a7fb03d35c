"""What can go wrong streaming a job: one family, one class per outcome.

Each class names what happened to the job, which is all a command line
needs to pick its exit status: JobError and PortError mean nothing was
sent (2), JobFailed that the job stopped part-way (1), StreamInterrupted
that the user stopped it (130).  str() is the user-facing message.
"""
from __future__ import annotations


class StreamError(Exception):
    """Base of every error ``printer.stream`` raises."""


class JobError(StreamError):
    """Nothing was sent: the G-code or the options are unusable (bad G-code,
    no commands, resume line out of range, non-positive timeout, unwritable log)."""


class PortError(StreamError):
    """Nothing was sent: the port cannot be opened (missing, not permitted, busy, bad URL)."""


class _Stopped(StreamError):
    """A job that stopped part-way; ``where`` says where (may be empty, e.g. during the
    handshake) and ``resume_from_line`` is the command line to resume from (None: none left
    or unknown).  Arguments are kept in ``args`` so the error pickles like any exception."""

    def __init__(self, reason: str, where: str = "", resume_from_line: int | None = None):
        super().__init__(reason, where, resume_from_line)
        self.reason, self.where, self.resume_from_line = reason, where, resume_from_line

    def __str__(self) -> str:
        return f"{self.reason}; {self.where}" if self.where else self.reason


class JobFailed(_Stopped):
    """The link failed mid-job: printer halted, port lost, printer stopped answering or
    reset, or an unexpected exception inside the link ("internal error (Type: msg)")."""


class StreamInterrupted(_Stopped):
    """Ctrl-C.  Raised after heaters, fan and motors off was sent; ``heaters_confirmed``
    says whether the printer acknowledged it."""

    def __init__(self, where: str = "", resume_from_line: int | None = None,
                 heaters_confirmed: bool = False):
        # no "interrupted" in the text: the type says it, and a CLI prints "interrupted: {e}"
        super().__init__("heaters, fan and motors off" if heaters_confirmed else
                         "the printer did not confirm heaters off; check it", where, resume_from_line)
        self.args = (where, resume_from_line, heaters_confirmed)
        self.heaters_confirmed = heaters_confirmed


__all__ = ["StreamError", "JobError", "PortError", "JobFailed", "StreamInterrupted"]
