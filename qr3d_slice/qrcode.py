"""The QR matrix, from segno and nothing else.

Rules from the part format: the ECC level is used exactly (boost_error=False),
never Micro QR, version null means the smallest that holds the data, and the
mode is the most compact one for the data (numeric, alphanumeric, or byte as
UTF-8).  segno picks numeric/alphanumeric/byte by itself; encoding="utf-8"
makes byte mode UTF-8 (segno would otherwise use ISO-8859-1 where it can,
and Kanji mode for Shift-JIS text, which the format does not offer).
"""

from __future__ import annotations

import numpy as np
import segno
from segno.encoder import DataOverflowError

from .errors import QR3DError

ECC_LEVELS = ("L", "M", "Q", "H")


def _make(data: str, ecc: str, version: int | None) -> segno.QRCode:
    return segno.make(data, error=ecc, version=version, micro=False,
                      boost_error=False, encoding="utf-8")


def qr_code(data: str, ecc: str = "M", version: int | None = None) -> segno.QRCode:
    """The segno symbol; QR3DError (path qr.data) when the data does not fit."""
    if ecc not in ECC_LEVELS:
        raise QR3DError(None, "qr.ecc", f"must be one of {', '.join(ECC_LEVELS)}, not {ecc!r}")
    if not data:
        raise QR3DError(None, "qr.data", "must not be empty")
    try:
        return _make(data, ecc, version)
    except DataOverflowError:
        raise QR3DError(None, "qr.data", _overflow_message(data, ecc, version)) from None


def qr_matrix(data: str, ecc: str = "M", version: int | None = None) -> np.ndarray:
    """(n, n) bool, True = dark module; row 0 is the top row as printed on
    paper, column 0 the left; no quiet zone."""
    code = qr_code(data, ecc, version)
    m = np.array([list(row) for row in code.matrix], dtype=np.uint8)
    assert m.shape[0] == m.shape[1] == 17 + 4 * code.version   # segno's matrix has no border
    return m.astype(bool)


def qr_version(data: str, ecc: str = "M", version: int | None = None) -> int:
    """The version used: `version` if given (and the data fits), else the smallest."""
    return int(qr_code(data, ecc, version).version)


def qr_mode(data: str, ecc: str = "M", version: int | None = None) -> str:
    """The encoding mode segno chose: 'numeric', 'alphanumeric' or 'byte'."""
    return str(qr_code(data, ecc, version).mode)


def modules(version: int) -> int:
    """Modules per side of a QR symbol of that version."""
    return 17 + 4 * version


def _fits(data: str, ecc: str, version: int | None) -> bool:
    try:
        _make(data, ecc, version)
        return True
    except DataOverflowError:
        return False


def _overflow_message(data: str, ecc: str, version: int | None) -> str:
    """Say how much fits and which version would do, for the error."""
    n = len(data)
    target = f"version {version}" if version else "any QR version (40 is the largest)"
    # the longest prefix that fits: binary search, ~12 segno calls at most
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if _fits(data[:mid], ecc, version):
            lo = mid
        else:
            hi = mid - 1
    msg = (f"{n} characters ({len(data.encode('utf-8'))} bytes as UTF-8) do not fit"
           f" into {target} at ECC level {ecc}; the first {lo} would")
    if version:
        need = next((v for v in range(version + 1, 41) if _fits(data, ecc, v)), None)
        msg += f"; the smallest version that holds it is {need}" if need else \
            "; no version holds it at this ECC level"
    return msg
