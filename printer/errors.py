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
    or unknown).  It is the first line that may not have run *if the board resets*: the
    acknowledged moves still in the printer's planner are counted as lost; a resumed run
    that finds the board still running continues after the last line it took instead.
    ``board_reset``: True if the host saw the board reset, False if it knows the board kept
    running, None if it cannot tell (port gone, no answer, halted).  Arguments are kept in
    ``args`` so the error pickles like any exception."""

    def __init__(self, reason: str, where: str = "", resume_from_line: int | None = None,
                 board_reset: bool | None = None):
        super().__init__(reason, where, resume_from_line, board_reset)
        self.reason, self.where, self.resume_from_line = reason, where, resume_from_line
        self.board_reset = board_reset

    def __str__(self) -> str:
        return f"{self.reason}; {self.where}" if self.where else self.reason


class JobFailed(_Stopped):
    """The link failed mid-job: printer halted, port lost, printer stopped answering or
    reset, or an unexpected exception inside the link ("internal error (Type: msg)")."""


class StreamInterrupted(_Stopped):
    """Ctrl-C.  Raised after heaters, fan and motors off was sent; ``heaters_confirmed``
    says whether the printer confirmed it, ``note`` why not when the host knows (a heating
    wait on a firmware without EMERGENCY_PARSER).  The board keeps running
    (``board_reset`` False) and finishes what it holds."""

    def __init__(self, where: str = "", resume_from_line: int | None = None,
                 heaters_confirmed: bool = False, board_reset: bool | None = False, note: str = ""):
        # no "interrupted" in the text: the type says it, and a CLI prints "interrupted: {e}"
        reason = ("heaters, fan and motors off" if heaters_confirmed else
                  "the printer did not confirm heaters off" + (f" ({note})" if note else "") + "; check it")
        super().__init__(reason, where, resume_from_line, board_reset)
        self.args = (where, resume_from_line, heaters_confirmed, board_reset, note)
        self.heaters_confirmed = heaters_confirmed
        self.note = note


__all__ = ["StreamError", "JobError", "PortError", "JobFailed", "StreamInterrupted"]
