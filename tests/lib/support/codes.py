"""QR matrices for the check tests."""

from __future__ import annotations

import numpy as np


def invert_data_modules(matrix: np.ndarray, fraction: float, seed: int = 1) -> np.ndarray:
    """`fraction` of the modules outside the finder patterns (and their
    separators) and the timing lines inverted."""
    n = matrix.shape[0]
    r, c = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    finder = ((r < 8) & (c < 8)) | ((r < 8) & (c >= n - 8)) | ((r >= n - 8) & (c < 8))
    free = np.flatnonzero(~finder & (r != 6) & (c != 6))
    pick = np.random.default_rng(seed).choice(free, int(round(fraction * free.size)), replace=False)
    out = matrix.copy().ravel()
    out[pick] = ~out[pick]
    return out.reshape(n, n)
