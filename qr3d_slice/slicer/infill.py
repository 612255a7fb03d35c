"""Hatching: parallel lines clipped to an area, for skin and sparse infill.

Lines are ``n . p = k * spacing`` for integer k (n the unit normal of the
hatch direction), anchored at the origin, so the sparse infill of
successive layers stands on itself.  All lines of an area are one shapely
array and one ``shapely.intersection`` call.

Patterns (``process.infill_pattern``):

* rectilinear: one direction per layer, spacing w / density, the angle
  turning by 90 degrees every layer (45 / -45 with the default angle);
* grid: both directions every layer, each at spacing 2 w / density (the
  same amount of plastic as rectilinear).

Solid skin is rectilinear at spacing w (100 %), 45 / -45 alternating.
"""

from __future__ import annotations

import numpy as np
import shapely

from .layer import as_multipolygon

MIN_SEGMENT = 0.5   # x road width: shorter hatch segments are not printed


def hatch(area, spacing: float, angle_deg: float, *, min_length: float = 0.0) -> np.ndarray:
    """Segments (K, 2, 2) of the hatch of ``area``, in scan order (by line,
    then along the line), every other line reversed (boustrophedon)."""
    area = as_multipolygon(area)
    if area.is_empty or spacing <= 0:
        return np.zeros((0, 2, 2))
    a = np.radians(angle_deg)
    d = np.array([np.cos(a), np.sin(a)])      # along the lines
    n = np.array([-np.sin(a), np.cos(a)])     # across them
    x0, y0, x1, y1 = area.bounds
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    pn, pd = corners @ n, corners @ d
    k = np.arange(np.ceil(pn.min() / spacing - 1e-9), np.floor(pn.max() / spacing + 1e-9) + 1)
    if len(k) == 0:
        return np.zeros((0, 2, 2))
    offs = k * spacing
    t0, t1 = pd.min() - 1.0, pd.max() + 1.0
    p0 = offs[:, None] * n + t0 * d
    p1 = offs[:, None] * n + t1 * d
    lines = shapely.linestrings(np.stack([p0, p1], axis=1))
    clipped = shapely.intersection(lines, area)
    parts, line_idx = shapely.get_parts(clipped, return_index=True)
    if len(parts) == 0:
        return np.zeros((0, 2, 2))
    is_line = (shapely.get_type_id(parts) == 1) & ~shapely.is_empty(parts)
    parts, line_idx = parts[is_line], line_idx[is_line]
    if len(parts) == 0:
        return np.zeros((0, 2, 2))
    # a clipped straight line is straight: keep its two ends
    first = shapely.get_coordinates(shapely.get_point(parts, 0))
    last = shapely.get_coordinates(shapely.get_point(parts, -1))
    seg = np.stack([first, last], axis=1)
    # orient along d, order by line then along it
    along = seg @ d                              # (K, 2)
    flip = along[:, 0] > along[:, 1]
    seg[flip] = seg[flip][:, ::-1]
    along[flip] = along[flip][:, ::-1]
    length = along[:, 1] - along[:, 0]
    keep = length > max(min_length, 1e-9)
    seg, line_idx, along = seg[keep], line_idx[keep], along[keep]
    order = np.lexsort((along[:, 0], line_idx))
    seg, line_idx = seg[order], line_idx[order]
    odd = (k[line_idx].astype(np.int64) % 2) == 1
    seg[odd] = seg[odd][:, ::-1]
    return seg


def skin_lines(area, width: float, layer_number: int) -> np.ndarray:
    """Solid (100 %) rectilinear skin, 45 / -45 degrees alternating."""
    angle = 45.0 if layer_number % 2 == 0 else -45.0
    return hatch(area, width, angle, min_length=MIN_SEGMENT * width)


def sparse_lines(area, width: float, density: float, pattern: str, base_angle: float,
                 layer_number: int) -> np.ndarray:
    """Sparse infill at ``density`` (0..1) of ``pattern`` (rectilinear | grid)."""
    if density <= 0:
        return np.zeros((0, 2, 2))
    density = min(density, 1.0)
    if pattern == "grid":
        spacing = 2.0 * width / density
        parts = [hatch(area, spacing, base_angle, min_length=MIN_SEGMENT * width),
                 hatch(area, spacing, base_angle + 90.0, min_length=MIN_SEGMENT * width)]
        return np.concatenate(parts)
    if pattern != "rectilinear":
        from ..errors import QR3DError
        raise QR3DError(None, "process.infill_pattern",
                        f"must be 'rectilinear' or 'grid', not {pattern!r}")
    angle = base_angle + (90.0 if layer_number % 2 else 0.0)
    return hatch(area, width / density, angle, min_length=MIN_SEGMENT * width)
