"""Write output files so that a reader never sees half of one, and a failed
run leaves nothing behind.

`check_outputs` runs before any work: every output path a command was given
must be writable (its folder exists, it is not a folder, it does not end in
a slash), so a bad name fails in a second, not after the slicing; and none
may be a file the run reads (the part file, its STEP file, the profile),
which writing would replace.

`write_outputs` writes a command's outputs all or none.  Each regular file
is staged as a temporary file in its destination's folder (same file
system, so the final rename is atomic), flushed and fsynced; only when every
one is staged are they renamed over their destinations.  A crash leaves the
old files or the new ones, never a torn mix.

Not every destination can be renamed over: a device (``/dev/null``) or a
FIFO is written into, never replaced (as root, replacing ``/dev/null`` with
a regular file would break the system); a symlink is followed, so its
target gets the new contents and the link stays; a replaced file keeps its
mode (and, where allowed, its owner).  ``-`` is stdout.
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from .errors import QR3DError

Output = tuple["str | os.PathLike", "bytes | str"]


def _fail(path, why: str) -> QR3DError:
    return QR3DError(str(path), None, why)


def _special(st: os.stat_result) -> bool:
    return stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) or stat.S_ISFIFO(st.st_mode)


def check_outputs(paths: Iterable[str | os.PathLike | None],
                  inputs: Iterable[tuple[str | os.PathLike, str]] = ()) -> None:
    """QR3DError for the first path that cannot be an output (None: none given).
    inputs: (path, what it is) of the files the run reads; none may be written."""
    seen = set()
    read = [(p, what) for p, what in inputs if str(p) != "-" and os.path.exists(p)]
    for p in paths:
        if p is None or str(p) == "-":
            continue
        text = str(p)
        if text.endswith(("/", os.sep)):
            raise _fail(p, "names a folder (it ends in a slash); give a file name")
        real = os.path.realpath(text)
        if real in seen:
            raise _fail(p, "is given for two outputs")
        seen.add(real)
        if os.path.exists(real):
            for src, what in read:
                if os.path.samefile(real, src):     # hard links and symlinks too
                    raise _fail(p, f"is {what}, which this run reads: writing it would "
                                   "replace it; give the output another name")
        if os.path.isdir(real):
            raise _fail(p, "is a folder; give a file name")
        folder = os.path.dirname(real) or "."
        if not os.path.isdir(folder):
            raise _fail(p, f"cannot write: no folder {os.path.dirname(text) or '.'}")
        if os.path.exists(real):
            if not os.access(real, os.W_OK):
                raise _fail(p, "cannot write: permission denied")
        elif not os.access(folder, os.W_OK | os.X_OK):
            raise _fail(p, f"cannot write in {os.path.dirname(text) or '.'}: permission denied")


@dataclass
class _Staged:
    path: str            # as the user gave it (for messages)
    target: str          # where the data goes (symlinks followed)
    data: bytes
    tmp: str | None = None   # the staged temporary file; None: written at commit


def write_outputs(outputs: Iterable[Output]) -> None:
    """Write every (path, data) (str is UTF-8), all or none.  QR3DError names
    the file that could not be written; then no output was changed."""
    staged: list[_Staged] = []
    stdout: list[bytes] = []
    try:
        for path, data in outputs:
            data = data.encode("utf-8") if isinstance(data, str) else bytes(data)
            if str(path) == "-":
                stdout.append(data)
                continue
            s = _Staged(str(path), os.path.realpath(path), data)
            _stage(s)
            staged.append(s)
    except BaseException:
        _discard(staged)
        raise
    for s in staged:
        _commit(s)
    for data in stdout:
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write data to path atomically ('-' is stdout); QR3DError naming the
    file when it cannot be written."""
    write_outputs([(path, data)])


def _stage(s: _Staged) -> None:
    try:
        st = os.stat(s.target)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise _fail(s.path, f"cannot write: {e.strerror or e}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise _fail(s.path, "is a folder; give a file name")
    if st is not None and _special(st):
        return                            # a device or FIFO: written into at commit
    folder = os.path.dirname(s.target)
    try:
        fd, s.tmp = tempfile.mkstemp(prefix=f".{os.path.basename(s.target)}.", suffix=".tmp",
                                     dir=folder)
    except OSError as e:
        raise _fail(s.path, f"cannot write: {e.strerror or e}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(s.data)
            f.flush()
            os.fsync(f.fileno())
        if st is not None:                # a replaced file keeps its mode and owner
            os.chmod(s.tmp, stat.S_IMODE(st.st_mode))
            try:
                os.chown(s.tmp, st.st_uid, st.st_gid)
            except OSError:
                pass
        else:                             # mkstemp makes 0600; give what open() would
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(s.tmp, 0o666 & ~umask)
    except OSError as e:
        raise _fail(s.path, f"cannot write: {e.strerror or e}") from None


def _discard(staged: list[_Staged]) -> None:
    for s in staged:
        if s.tmp:
            try:
                os.unlink(s.tmp)
            except OSError:
                pass


def _commit(s: _Staged) -> None:
    try:
        if s.tmp is None:
            with open(s.target, "wb") as f:   # a device or FIFO
                f.write(s.data)
            return
        os.replace(s.tmp, s.target)
    except OSError as e:
        raise _fail(s.path, f"cannot write: {e.strerror or e}") from None
    _fsync_dir(Path(s.target).parent)


def _fsync_dir(folder: Path) -> None:
    # makes the rename itself durable; not possible on every platform
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
