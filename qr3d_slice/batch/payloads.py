"""The batch's list of payloads: a CSV (one column is the payload, the others
are carried into the manifest) or a text file with one payload a line.

Everything is checked before any work starts: the file decodes as UTF-8, the
CSV is well formed (a header, no duplicate column names, every row as wide
as the header), the column exists, no payload is empty or repeated, and
every payload fits the code's version and ECC level.  Errors name the file
and the row: ``serials.csv: row 7 (line 8): ...``.

Rows are numbered from 1 in the order of the file (a CSV's header is not a
row; a text file's blank lines are skipped but keep their line numbers).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field

from ..errors import QR3DError
from ..qrcode import qr_version

CSV_SUFFIXES = (".csv", ".tsv")
MAX_BYTES = 512 * 1024 * 1024         # a list larger than this is not a list of payloads
DEFAULT_COLUMNS = ("payload", "data", "url", "serial")


@dataclass(frozen=True)
class Row:
    row: int                       # 1-based, in file order
    line: int                      # the line the row starts on
    payload: str
    carried: dict = field(default_factory=dict)   # the CSV's other columns
    version: int = 0               # the QR version this payload's code uses


def _fail(file: str, message: str) -> QR3DError:
    return QR3DError(file, None, message)


def _text(path: str) -> str:
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except IsADirectoryError:
        raise _fail(path, "is a folder, not a list of payloads") from None
    except OSError as e:
        raise _fail(path, f"cannot read the list of payloads: {e.strerror or e}") from None
    if len(raw) > MAX_BYTES:
        raise _fail(path, f"is larger than {MAX_BYTES >> 20} MiB")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise _fail(path, f"line {line}: not UTF-8 (byte {e.start})") from None
    if "\x00" in text:
        line = text[:text.index("\x00")].count("\n") + 1
        raise _fail(path, f"line {line}: holds a NUL character: not a text file")
    return text


def read_rows(path: str, column: str | None = None) -> tuple[list[Row], list[str]]:
    """(rows, carried column names).  A .csv/.tsv file is a table; anything
    else a text file with one payload a line (--column then is an error)."""
    text = _text(path)
    if path.lower().endswith(CSV_SUFFIXES):
        return _csv_rows(path, text, column, "\t" if path.lower().endswith(".tsv") else ",")
    if column is not None:
        raise _fail(path, "--column picks a column of a CSV file (.csv); this is a text file "
                    "with one payload a line")
    rows = []
    for k, line in enumerate(text.splitlines(), 1):
        payload = line.strip("\r\n")
        if not payload.strip():
            continue
        rows.append(Row(len(rows) + 1, k, payload))
    if not rows:
        raise _fail(path, "holds no payloads (an empty list)")
    _no_repeats(path, rows)
    return rows, []


def _csv_rows(path: str, text: str, column: str | None, delimiter: str):
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter, strict=True)
    try:
        records = []
        while True:
            line = reader.line_num + 1
            try:
                rec = next(reader)
            except StopIteration:
                break
            records.append((line, rec))
    except csv.Error as e:
        raise _fail(path, f"line {reader.line_num}: not valid CSV: {e}") from None
    records = [(ln, r) for ln, r in records if any(c.strip() for c in r)]   # blank lines
    if not records:
        raise _fail(path, "holds no payloads (an empty file; a CSV needs a header line and rows)")
    _, header = records[0]
    header = [h.strip() for h in header]
    for i, h in enumerate(header):
        if not h:
            raise _fail(path, f"line 1: column {i + 1} of the header has no name")
        if header.index(h) != i:
            raise _fail(path, f"line 1: the header names column {h!r} twice")
    if column is None:
        if len(header) == 1:
            column = header[0]
        else:
            column = next((c for c in DEFAULT_COLUMNS if c in header), None)
            if column is None:
                raise _fail(path, f"which column is the payload? give --column (columns: "
                            f"{', '.join(header)})")
    if column not in header:
        raise _fail(path, f"no column {column!r} (columns: {', '.join(header)})")
    ci = header.index(column)
    carried = [h for h in header if h != column]
    rows = []
    for line, rec in records[1:]:
        n = len(rows) + 1
        if len(rec) != len(header):
            raise _fail(path, f"row {n} (line {line}): {len(rec)} fields, the header has "
                        f"{len(header)}")
        payload = rec[ci]
        if not payload.strip():
            raise _fail(path, f"row {n} (line {line}): the payload ({column}) is empty")
        rows.append(Row(n, line, payload, {h: rec[i] for i, h in enumerate(header) if i != ci}))
    if not rows:
        raise _fail(path, "holds no payloads (a header and no rows: an empty list)")
    _no_repeats(path, rows)
    return rows, carried


def _no_repeats(path: str, rows: list[Row]) -> None:
    seen: dict[str, Row] = {}
    for r in rows:
        if r.payload in seen:
            raise _fail(path, f"row {r.row} (line {r.line}): repeats row {seen[r.payload].row}'s "
                        f"payload {r.payload!r}: every part carries its own code")
        seen[r.payload] = r


def resolve_versions(path: str, rows: list[Row], ecc: str, version: int | None) -> list[Row]:
    """Each row with the QR version its code uses: `version` when fixed (the
    payload must fit it), else the smallest that holds the payload (as a part
    file with that qr.data would get).  The first payload that does not fit
    fails with its row number, before any work."""
    from dataclasses import replace
    out = []
    for r in rows:
        try:
            v = qr_version(r.payload, ecc, version)
        except QR3DError as e:
            raise _fail(path, f"row {r.row} (line {r.line}): the payload {_short(r.payload)} "
                        f"does not fit: {e.message}") from None
        out.append(replace(r, version=v))
    return out


def _short(s: str, n: int = 40) -> str:
    return repr(s if len(s) <= n else s[:n] + "...")
