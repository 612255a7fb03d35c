"""Step 1: the QR code's knot lines, buffer zone and offset points (paper §3).

Planar coordinates of C_QR: origin at the code's centre, x along the
columns, y up; seen from outside (looking along -k) the code reads as on
paper, so module (row 0, column 0) is at -x, +y.

Per direction there are N_QR + 7 knot lines (N_QR = 4 n): 3 equal intervals
across the buffer zone (width l_b = 0.01 l) on each side, and the 1:4:4:1
grid on every module (lines at 0, 0.1, 0.5, 0.9 of each module and the far
edge).  The paper projects exactly these (N_QR + 7)^2 grid points.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

MODULE_GRID = (0.0, 0.1, 0.5, 0.9)   # the 1:4:4:1 split of a module
BUFFER_RATIO = 0.01                  # l_b = 0.01 l (paper §3)
BUFFER_INTERVALS = 3                 # knot intervals across the buffer zone (paper §3, u_B..u_C)


@dataclass(frozen=True)
class CodeGrid:
    matrix: np.ndarray   # (n, n) bool, True = dark, row 0 at the top
    module_mm: float     # l_m

    @property
    def n(self) -> int:
        return self.matrix.shape[0]

    @property
    def size_mm(self) -> float:
        """l, the side of the code square."""
        return self.n * self.module_mm

    @property
    def buffer_mm(self) -> float:
        return BUFFER_RATIO * self.size_mm

    @property
    def n_qr(self) -> int:
        """N_QR, knot intervals across the code."""
        return len(MODULE_GRID) * self.n

    @cached_property
    def lines(self) -> np.ndarray:
        """The N_QR + 7 knot-line coordinates (the same along x and y)."""
        half, lb = 0.5 * self.size_mm, self.buffer_mm
        buf = np.arange(BUFFER_INTERVALS) / BUFFER_INTERVALS * lb
        code = (np.arange(self.n)[:, None] + np.array(MODULE_GRID)).ravel() * self.module_mm - half
        return np.concatenate([-half - lb + buf, code, [half], half + lb - buf[::-1]])

    @property
    def half_extent(self) -> float:
        """Half the side of code plus buffer zone."""
        return 0.5 * self.size_mm + self.buffer_mm

    def module_index(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) of the module containing each planar point."""
        half = 0.5 * self.size_mm
        col = np.floor((np.asarray(x) + half) / self.module_mm).astype(int)
        row = np.floor((half - np.asarray(y)) / self.module_mm).astype(int)
        return row, col

    def dark_at(self, x, y) -> np.ndarray:
        """Module darkness at planar points; outside the code is light."""
        row, col = self.module_index(x, y)
        inside = (row >= 0) & (row < self.n) & (col >= 0) & (col < self.n)
        out = np.zeros(np.shape(row), dtype=bool)
        out[inside] = self.matrix[row[inside], col[inside]]
        return out

    def offset_mask(self, x, y) -> np.ndarray:
        """Offset points: all four cells around the point are dark.

        A point on a knot line touches cells of two (or four) modules; one
        inside a module touches only that module's cells.  Probing a hair to
        each side covers both cases.
        """
        eps = 1e-6 * self.module_mm
        x, y = np.asarray(x, float), np.asarray(y, float)
        return (self.dark_at(x - eps, y - eps) & self.dark_at(x + eps, y - eps)
                & self.dark_at(x - eps, y + eps) & self.dark_at(x + eps, y + eps))

    def module_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Planar centres (x, y) of all modules, each (n, n) indexed [row, col]."""
        half = 0.5 * self.size_mm
        c = (np.arange(self.n) + 0.5) * self.module_mm
        return np.meshgrid(c - half, half - c, indexing="xy")
