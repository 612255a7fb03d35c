"""Write output files so that a reader never sees half of one.

The data goes to a temporary file in the destination's folder (same file
system, so the final rename is atomic), is flushed and fsynced, and then
replaces the destination with os.replace.  A crash leaves either the old
file or the new one, never a torn mix.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from .errors import QR3DError


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write data (str is encoded as UTF-8) to path atomically; '-' is stdout.

    Raises QR3DError naming the file when it cannot be written.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    if str(path) == "-":
        out = sys.stdout.buffer
        out.write(data)
        out.flush()
        return
    path = Path(path)
    folder = path.parent
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise QR3DError(str(path), None, f"cannot write: {e.strerror or e}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file 0600; give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise QR3DError(str(path), None, f"cannot write: {e.strerror or e}") from None
        raise
    _fsync_dir(folder)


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
