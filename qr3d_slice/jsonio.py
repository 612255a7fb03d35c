"""Strict JSON in, tidy JSON out.

The part format asks for strict JSON: at most 32 MiB, no NaN / Infinity
literals, no number that overflows a double, no repeated key, no nesting
deeper than 64, valid UTF-8.  Python's json module accepts most of those, so
this module wraps it:

* size is checked by fstat before reading, and reading stops at 32 MiB + 1
  bytes (for pipes and stdin, which have no size);
* nesting depth is measured on the raw bytes with numpy before parsing, so a
  file of a million ``[`` never reaches the recursive parser;
* the parse hooks mark repeated keys, non-finite constants and overflowing
  numbers; only when something was marked is the tree walked (iteratively)
  to name the offending value by its JSON path.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from typing import Any

import numpy as np

from .errors import QR3DError, json_path

MAX_BYTES = 32 * 1024 * 1024
MAX_DEPTH = 64


# ---------------------------------------------------------------- reading

def read_bytes_limited(path: str | os.PathLike, limit: int = MAX_BYTES) -> bytes:
    """The file's bytes ('-' is stdin), refusing more than `limit` bytes
    without reading them: by size for a regular file, by count otherwise."""
    name = str(path)
    if name == "-":
        data = sys.stdin.buffer.read(limit + 1)
        if len(data) > limit:
            raise QR3DError("-", "$", f"input larger than {_mib(limit)}; refused")
        return data
    try:
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            if st.st_size > limit:
                raise QR3DError(name, "$", f"file is {st.st_size} bytes, larger than"
                                f" {_mib(limit)}; refused")
            data = f.read(limit + 1)   # a file can grow between fstat and read
    except IsADirectoryError:
        raise QR3DError(name, None, "is a folder, not a file") from None
    except OSError as e:
        raise QR3DError(name, None, f"cannot read: {e.strerror or e}") from None
    if len(data) > limit:
        raise QR3DError(name, "$", f"file larger than {_mib(limit)}; refused")
    return data


def _mib(n: int) -> str:
    return f"{n // (1024 * 1024)} MiB" if n % (1024 * 1024) == 0 else f"{n} bytes"


def load_json_file(path: str | os.PathLike) -> dict:
    """Read a strict-JSON document whose top level is an object."""
    return loads_strict(read_bytes_limited(path), file=str(path))


class _Bad:
    """Stands in for a value the hooks refused, so its path can be found."""
    __slots__ = ("message",)

    def __init__(self, message: str):
        self.message = message


class _Obj(dict):
    """An object from the parser that had a repeated key."""
    __slots__ = ("repeated",)


def loads_strict(data: bytes | str, *, file: str = "<json>") -> dict:
    """Parse strict JSON; the top level must be an object."""
    if isinstance(data, bytes):
        text = _decode(data, file)
        raw = data
    else:
        text = data
        raw = data.encode("utf-8", "surrogatepass")
    if text.startswith("\ufeff"):
        # RFC 8259 lets a parser ignore a byte order mark; editors add one
        text = text[1:]
        raw = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw
    if not text.strip():
        raise QR3DError(file, "$", "empty file: expected a JSON object")
    _check_depth(raw, text, file)

    marked = False

    def mark(message: str) -> _Bad:
        nonlocal marked
        marked = True
        return _Bad(message)

    def pairs(items: list[tuple[str, Any]]) -> dict:
        nonlocal marked
        obj = dict(items)
        if len(obj) != len(items):
            seen: set[str] = set()
            dup = next(k for k, _ in items if k in seen or seen.add(k))
            obj = _Obj(obj)
            obj.repeated = dup
            marked = True
        return obj

    def parse_constant(name: str):
        return mark(f"{name} is not allowed in strict JSON")

    def parse_float(s: str):
        x = float(s)
        if math.isinf(x):
            return mark(f"number {_short(s)} overflows a double")
        return x

    def parse_int(s: str):
        digits = len(s) - (s[0] == "-")
        if digits > 309:     # more digits than any finite double has
            return mark(f"number {_short(s)} overflows a double")
        v = int(s)
        try:
            float(v)
        except OverflowError:
            return mark(f"number {_short(s)} overflows a double")
        return v

    # the C scanner's own float/int are much faster than Python hooks; use
    # the hooks only when the text might hold an overflowing number
    number_hooks = {"parse_float": parse_float, "parse_int": parse_int} \
        if _maybe_huge_number(raw) else {}
    try:
        doc = json.loads(text, object_pairs_hook=pairs, parse_constant=parse_constant,
                         **number_hooks)
    except json.JSONDecodeError as e:
        raise QR3DError(file, "$", f"invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:  # not reached after the depth check; belt and braces
        raise QR3DError(file, "$", f"nesting deeper than {MAX_DEPTH}") from None
    if marked:
        _raise_marked(doc, file)
    if not isinstance(doc, dict):
        raise QR3DError(file, "$", f"the top level must be a JSON object, not {type_name(doc)}")
    return doc


def _short(s: str) -> str:
    return s if len(s) <= 24 else s[:20] + "..."


def _decode(data: bytes, file: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line, col = _line_col(data, e.start)
        raise QR3DError(file, "$", f"not valid UTF-8 at line {line}, column {col}"
                        f" (byte offset {e.start})") from None


def _line_col(raw: bytes, offset: int) -> tuple[int, int]:
    line = raw.count(b"\n", 0, offset) + 1
    col = offset - (raw.rfind(b"\n", 0, offset) + 1) + 1
    return line, col


# A JSON string: quote, then runs of plain characters or escapes, quote.
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_BRACKET_STEP = np.zeros(256, dtype=np.int32)
_BRACKET_STEP[[ord("["), ord("{")]] = 1
_BRACKET_STEP[[ord("]"), ord("}")]] = -1
# text that may hold a number overflowing a double: a 3-digit exponent or a
# very long digit run; only then are the (slow, per-number) hooks needed
_BIG_EXPONENT = re.compile(rb"[eE][+-]?0*[1-9][0-9]{2,}")
_DIGITS_TO_1 = bytes(0x31 if 0x30 <= c <= 0x39 else 0x30 for c in range(256))


def _check_depth(raw: bytes, text: str, file: str) -> None:
    """Refuse nesting deeper than MAX_DEPTH, counting brackets outside strings."""
    b = np.frombuffer(raw, dtype=np.uint8)
    pos = np.flatnonzero(_BRACKET_STEP[b])      # where the brackets are
    if np.count_nonzero(_BRACKET_STEP[b[pos]] > 0) <= MAX_DEPTH:
        return                                  # too few openings to be too deep
    step = _BRACKET_STEP[b[pos]]
    # brackets inside strings do not count: find the string around each one
    spans = np.array([m.span() for m in _STRING.finditer(raw)], dtype=np.int64).reshape(-1, 2)
    if len(spans):
        k = np.searchsorted(spans[:, 0], pos, side="right") - 1
        inside = (k >= 0) & (pos < spans[np.maximum(k, 0), 1])
        step = np.where(inside, 0, step)
    depth = np.cumsum(step, dtype=np.int32)
    too_deep = np.flatnonzero(depth > MAX_DEPTH)
    if len(too_deep):
        line, col = _line_col(raw, int(pos[too_deep[0]]))
        raise QR3DError(file, "$", f"nesting deeper than {MAX_DEPTH} at line {line}, column {col}")


def _maybe_huge_number(raw: bytes) -> bool:
    """Could the text hold a number that overflows a double?  True for a
    3-digit exponent or a run of 300 digits (strings included: a false alarm
    only costs the slow, exact hooks)."""
    if _BIG_EXPONENT.search(raw):
        return True
    # digits -> "1", all else -> "0"; bytes.find is fast C
    return b"1" * 300 in raw.translate(_DIGITS_TO_1)


def _raise_marked(doc: Any, file: str) -> None:
    """Walk the tree (depth-first, in document order) to the first marked value."""
    stack: list[tuple[Any, tuple]] = [(doc, ())]
    while stack:
        node, path = stack.pop()
        if isinstance(node, _Bad):
            raise QR3DError(file, json_path(*path), node.message)
        if isinstance(node, _Obj):
            raise QR3DError(file, json_path(*path, node.repeated),
                            f"repeated key {node.repeated!r}")
        if isinstance(node, dict):
            stack.extend((v, path + (k,)) for k, v in reversed(list(node.items())))
        elif isinstance(node, list):
            # lists of plain numbers are the bulk of a part: skip them fast
            if all(type(x) in (float, int) for x in node):
                continue
            stack.extend((v, path + (i,)) for i, v in reversed(list(enumerate(node))))


def type_name(v: Any) -> str:
    """JSON's name for a Python value's type, for messages."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


# ---------------------------------------------------------------- writing

def dumps_pretty(obj: Any, indent: int = 2) -> str:
    """JSON text laid out like the examples: objects one key a line, a list
    of scalars or of small lists (a row of control points) on one line.
    Refuses NaN / Infinity (allow_nan=False) so qr3d never writes what it
    would refuse to read."""
    out: list[str] = []
    _emit(obj, 0, indent, out)
    return "".join(out) + "\n"


def _flat(v: Any) -> bool:
    return not isinstance(v, (list, dict)) or (
        isinstance(v, list) and all(not isinstance(x, (list, dict)) for x in v))


def _emit(v: Any, level: int, indent: int, out: list[str]) -> None:
    pad = " " * (indent * (level + 1))
    end = " " * (indent * level)
    if isinstance(v, dict):
        if not v:
            out.append("{}")
            return
        out.append("{\n")
        for i, (k, x) in enumerate(v.items()):
            out.append(pad + json.dumps(k, ensure_ascii=False) + ": ")
            _emit(x, level + 1, indent, out)
            out.append(",\n" if i < len(v) - 1 else "\n")
        out.append(end + "}")
    elif isinstance(v, list) and v and not all(_flat(x) for x in v):
        out.append("[\n")
        for i, x in enumerate(v):
            out.append(pad)
            _emit(x, level + 1, indent, out)
            out.append(",\n" if i < len(v) - 1 else "\n")
        out.append(end + "]")
    else:
        out.append(json.dumps(v, ensure_ascii=False, allow_nan=False, separators=(", ", ": ")))
