"""The occluder of the obscurance rays: a height field in the QR frame.

Near the code the (grooved) surface is a graph z = h(x, y) over the xy plane
of the 3D QR frame (k = z, grooves go along -k); material lies *below* it.
The caller samples it on a regular grid (`HeightField`); NaN samples mean "no
surface here".  Cell (i, j) spans [x0 + i dx, x0 + (i+1) dx] x [y0 + j dx,
y0 + (j+1) dx]; its surface is the bilinear interpolant of its 4 corner
samples, and a cell with any NaN corner is empty (never hit).  Outside the
grid there is no occluder.  Bilinear patches of neighbouring cells agree on
their shared edge, so the surface is continuous and no ray leaks between
cells; it deviates from the B-spline by O(curvature dx^2), which the caller
controls with dx.

Every tracer (trace_numpy.py, trace_numba.py) takes a field and a batch of
rays (origins, dirs, t_max); `check_trace_args` is their common argument
check, kept here so that the tracers share it without importing one another.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["HeightField", "CELL_PAD", "check_trace_args", "vector_pair"]

CELL_PAD = 2      # empty cells around the grid in the cell tables


@dataclass(frozen=True, eq=False)
class HeightField:
    """Heights z = h(x, y) sampled at (x0 + i dx, y0 + j dx): heights[i, j].

    ``heights`` is (nx, ny) with nx, ny >= 2; NaN = no surface (a cell with
    any NaN corner is empty).  The array is copied and frozen.
    """

    x0: float
    y0: float
    dx: float
    heights: np.ndarray

    def __post_init__(self):
        h = np.array(self.heights, dtype=float)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"heights must be (nx, ny) with nx, ny >= 2, got {h.shape}")
        if np.isinf(h).any():
            raise ValueError("heights must be finite or NaN")
        if not (np.isfinite(self.dx) and self.dx > 0):
            raise ValueError(f"dx must be positive, got {self.dx!r}")
        if not (np.isfinite(self.x0) and np.isfinite(self.y0)):
            raise ValueError("x0, y0 must be finite")
        h.setflags(write=False)
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "x0", float(self.x0))
        object.__setattr__(self, "y0", float(self.y0))
        object.__setattr__(self, "dx", float(self.dx))

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the sampled region."""
        nx, ny = self.shape
        return (self.x0, self.x0 + (nx - 1) * self.dx,
                self.y0, self.y0 + (ny - 1) * self.dx)

    @cached_property
    def _cells(self):
        """Per cell: bilinear coefficients and the highest corner.

        Cells are indexed on the grid padded by CELL_PAD empty cells on each
        side, flat index (i+P)*(ny-1+2P) + (j+P) for cell (i, j): a ray that
        steps off the grid (rounding at the exit, and the one step a ray takes
        after it is done) lands in an empty cell, never in the next row.  coef[:, c] = (h00, e, f, g) with h(u, v) = h00 + e u + f v +
        g u v on the unit square; cmax[c] = -inf for empty cells.  Also the
        unpadded (nx-1, ny-1) cell maxima.
        """
        h = self.heights
        nx, ny = h.shape
        h00, h10, h01, h11 = h[:-1, :-1], h[1:, :-1], h[:-1, 1:], h[1:, 1:]
        P = CELL_PAD
        coef = np.zeros((nx - 1 + 2 * P, ny - 1 + 2 * P, 4))
        coef[P:-P, P:-P] = np.stack([h00, h10 - h00, h01 - h00, h00 - h10 - h01 + h11],
                                    axis=-1)
        cmax = np.maximum(np.maximum(h00, h10), np.maximum(h01, h11))
        empty = np.isnan(cmax)
        cmax = np.where(empty, -np.inf, cmax)
        coef[P:-P, P:-P][empty] = 0.0
        cmax_pad = np.full(coef.shape[:2], -np.inf)
        cmax_pad[P:-P, P:-P] = cmax
        return np.ascontiguousarray(coef.reshape(-1, 4).T), cmax_pad.ravel(), cmax

    @cached_property
    def _pyramid(self) -> list:
        """Level 0 of `_max_levels`: the cell maxima, float32 rounded up."""
        cmax = self._cells[2]
        c32 = cmax.astype(np.float32)
        low = c32.astype(np.float64) < cmax
        c32[low] = np.nextafter(c32[low], np.float32(np.inf))
        return [c32]

    def _max_levels(self, k_max: int) -> np.ndarray:
        """Maxima of the cell maxima over Chebyshev radii r_k = 2^k - 1, k <= k_max.

        levels[k, i, j] >= the highest corner of every cell within r_k cells
        of cell (i, j) (float32, rounded up: conservative).  Built lazily by
        doubling: the radius-r_k maxima at offsets -(r_k+1), 0, r_k+1 along
        each axis cover radius 2 r_k + 1.
        """
        levels = self._pyramid
        while len(levels) <= k_max:
            w = levels[-1]
            s = 2 ** (len(levels) - 1)  # r_k + 1
            for ax in (0, 1):
                src = w
                w = src.copy()
                a = [slice(None)] * 2
                b = [slice(None)] * 2
                a[ax], b[ax] = slice(s, None), slice(None, -s)
                if s < src.shape[ax]:
                    np.maximum(w[tuple(a)], src[tuple(b)], out=w[tuple(a)])
                    np.maximum(w[tuple(b)], src[tuple(a)], out=w[tuple(b)])
            levels.append(w)
        return levels

    def height(self, x, y) -> np.ndarray:
        """The bilinear surface at (x, y); NaN outside the grid or in empty cells."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        nx, ny = self.shape
        gx = (x - self.x0) / self.dx
        gy = (y - self.y0) / self.dx
        inside = (gx >= 0) & (gx <= nx - 1) & (gy >= 0) & (gy <= ny - 1)
        ix = np.clip(np.floor(np.where(inside, gx, 0)), 0, nx - 2).astype(np.int64)
        iy = np.clip(np.floor(np.where(inside, gy, 0)), 0, ny - 2).astype(np.int64)
        coef, cmax, _ = self._cells
        c = (ix + CELL_PAD) * (ny - 1 + 2 * CELL_PAD) + (iy + CELL_PAD)
        u, v = gx - ix, gy - iy
        h00, e, f, g = coef[:, c]
        z = h00 + e * u + f * v + g * u * v
        return np.where(inside & np.isfinite(cmax[c]), z, np.nan)


# --------------------------------------------------------------------------
# the tracers' arguments
# --------------------------------------------------------------------------

def vector_pair(a, b, names: str, n: str):
    """Two finite (n, 3) float arrays of the same shape, or a ValueError."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or b.shape != a.shape:
        raise ValueError(f"{names} must both be ({n}, 3), got {a.shape}, {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError(f"{names} must be finite")
    return a, b


def check_trace_args(origins, dirs, t_max):
    """origins, dirs as finite (M, 3) float arrays, t_max finite and >= 0, or a ValueError."""
    o, d = vector_pair(origins, dirs, "origins and dirs", "M")
    if not (np.isfinite(t_max) and t_max >= 0):
        raise ValueError(f"t_max must be finite and >= 0, got {t_max!r}")
    return o, d
