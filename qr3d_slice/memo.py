"""Results of pure stage functions by the content of their inputs.

A batch of codes slices one part many times, and each slice differs from
the last only where its code's grooves reach: the other patches, the layers
they alone make and those layers' walls, skins and roads are the same.  A
`Memo` lets a stage look a result up by a digest of everything it was
computed from, so a repeat is found by its content, never by position or
by a promise that "this layer did not change": a key that misses one input
would be a bug in its stage, and the batch tests compare every code's
G-code with a fresh slice's.

Without a memo (``memo=None``, what a single `qr3d slice` passes) every
stage computes as before.  A memo lives in one process and holds at most
``max_entries`` results, the least recently used going first: what every
code shares is used by every code and stays, what one code alone made
(its grooved layers) ages out.
"""

from __future__ import annotations

import hashlib
from collections import Counter, OrderedDict
from typing import Any, Callable

import numpy as np

MISSING = object()


def digest(*parts: Any) -> bytes:
    """A 16-byte BLAKE2b of arrays (dtype, shape and bytes), bytes, strings,
    numbers, None and tuples/lists of these, in order."""
    h = hashlib.blake2b(digest_size=16)

    def feed(x):
        if isinstance(x, np.ndarray):
            a = np.ascontiguousarray(x)
            h.update(f"a{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        elif isinstance(x, (bytes, bytearray, memoryview)):
            h.update(b"b%d:" % len(x))
            h.update(x)
        elif isinstance(x, (tuple, list)):
            h.update(b"(%d" % len(x))
            for y in x:
                feed(y)
            h.update(b")")
        elif x is None or isinstance(x, (str, int, float, bool, np.generic)):
            s = repr(x).encode()
            h.update(b"s%d:" % len(s))
            h.update(s)
        else:
            raise TypeError(f"digest: cannot digest a {type(x).__name__}")

    for p in parts:
        feed(p)
    return h.digest()


class Memo:
    """kind -> key -> value, with hit and miss counts per kind."""

    def __init__(self, max_entries: int = 2000):
        self.max_entries = max_entries
        self._d: OrderedDict[tuple[str, bytes], Any] = OrderedDict()
        self.hits: Counter[str] = Counter()
        self.misses: Counter[str] = Counter()

    def get(self, kind: str, key: bytes) -> Any:
        v = self._d.get((kind, key), MISSING)
        if v is MISSING:
            self.misses[kind] += 1
        else:
            self.hits[kind] += 1
            self._d.move_to_end((kind, key))
        return v

    def put(self, kind: str, key: bytes, value: Any) -> Any:
        self._d[(kind, key)] = value
        self._d.move_to_end((kind, key))
        while len(self._d) > self.max_entries:
            self._d.popitem(last=False)
        return value

    def get_or(self, kind: str, key: bytes, compute: Callable[[], Any]) -> Any:
        v = self.get(kind, key)
        return self.put(kind, key, compute()) if v is MISSING else v

    def __len__(self) -> int:
        return len(self._d)

    def summary(self) -> str:
        kinds = sorted(set(self.hits) | set(self.misses))
        return ", ".join(f"{k} {self.hits[k]}/{self.hits[k] + self.misses[k]}" for k in kinds)
