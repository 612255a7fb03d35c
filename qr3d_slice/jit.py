"""The one way qr3d compiles a kernel: numba.njit, cached on disk.

`njit(**options)` is numba.njit(cache=True, fastmath=False,
error_model="numpy", **options).  ``error_model="numpy"``: a float division
by zero gives inf/NaN (as in numpy) instead of raising, and costs no check
per division.  No fastmath: the kernels reproduce their numpy references'
operations in the same order, to the bit or to rounding.

Caching: numba picks the cache directory when a function is decorated (at
import): NUMBA_CACHE_DIR, else __pycache__ beside the module, else its
user-wide cache directory, silently taking the next one that is writable;
with none it raises.  Then the kernel is compiled in every process instead
(seconds, not a failure).  A fresh install compiles each kernel once, on
first use (about 10 s in all); loading them from the cache takes ~0.4 s
for numba's start-up and ~15 ms a kernel.
"""

from __future__ import annotations

import numba

__all__ = ["njit"]


def njit(**options):
    options = dict(fastmath=False, error_model="numpy", **options)

    def decorate(func):
        try:
            return numba.njit(cache=True, **options)(func)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return numba.njit(cache=False, **options)(func)

    return decorate
