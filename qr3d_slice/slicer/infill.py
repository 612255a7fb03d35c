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

Consecutive lines are joined into zigzags where the connector between a
line's end and the next line's start runs inside the area: fewer travels,
and the connector fills the notches a row of round line ends leaves along
an edge (it matters in the narrow white areas of a QR code).
"""

from __future__ import annotations

import numpy as np
import shapely

from .layer import as_multipolygon

MIN_SEGMENT = 0.5   # x road width: shorter hatch segments are not printed


def hatch(area, spacing: float, angle_deg: float, *, min_length: float = 0.0,
          return_lines: bool = False):
    """Segments (K, 2, 2) of the hatch of ``area``, in scan order (by line,
    then along the line), every other line reversed (boustrophedon); with
    ``return_lines`` also each segment's line number (K,)."""
    area = as_multipolygon(area)
    none = (np.zeros((0, 2, 2)), np.zeros(0, dtype=np.int64))
    if area.is_empty or spacing <= 0:
        return none if return_lines else none[0]
    a = np.radians(angle_deg)
    d = np.array([np.cos(a), np.sin(a)])      # along the lines
    n = np.array([-np.sin(a), np.cos(a)])     # across them
    x0, y0, x1, y1 = area.bounds
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    pn, pd = corners @ n, corners @ d
    k = np.arange(np.ceil(pn.min() / spacing - 1e-9), np.floor(pn.max() / spacing + 1e-9) + 1)
    if len(k) == 0:
        return none if return_lines else none[0]
    offs = k * spacing
    t0, t1 = pd.min() - 1.0, pd.max() + 1.0
    p0 = offs[:, None] * n + t0 * d
    p1 = offs[:, None] * n + t1 * d
    lines = shapely.linestrings(np.stack([p0, p1], axis=1))
    clipped = shapely.intersection(lines, area)
    parts, line_idx = shapely.get_parts(clipped, return_index=True)
    if len(parts) == 0:
        return none if return_lines else none[0]
    is_line = (shapely.get_type_id(parts) == 1) & ~shapely.is_empty(parts)
    parts, line_idx = parts[is_line], line_idx[is_line]
    if len(parts) == 0:
        return none if return_lines else none[0]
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
    # scan order: line by line; odd lines run backwards (segments and their order)
    odd = (k[line_idx].astype(np.int64) % 2) == 1
    order = np.lexsort((np.where(odd, -along[:, 0], along[:, 0]), line_idx))
    seg, line_idx, odd = seg[order], line_idx[order], odd[order]
    seg[odd] = seg[odd][:, ::-1]
    return (seg, line_idx) if return_lines else seg


def connect(seg: np.ndarray, line_idx: np.ndarray, area, max_gap: float) -> list[np.ndarray]:
    """Join hatch segments in scan order into zigzag polylines: the end of
    one line to the start of the next line when they are at most
    ``max_gap`` apart and the connector stays inside ``area`` (it runs
    along the area's edge and fills the notches between line ends)."""
    if len(seg) == 0:
        return []
    join = np.zeros(len(seg) - 1, dtype=bool)
    if len(seg) > 1:
        a, b = seg[:-1, 1], seg[1:, 0]
        cand = (np.diff(line_idx) == 1) & (np.hypot(*(b - a).T) <= max_gap)
        if cand.any():
            inside = as_multipolygon(area).buffer(1e-6)
            shapely.prepare(inside)
            conn = shapely.linestrings(np.stack([a[cand], b[cand]], axis=1))
            join[cand] = shapely.covered_by(conn, inside)
    pts = seg.reshape(-1, 2)
    cuts = 2 * (np.flatnonzero(~join) + 1)
    return [p for p in np.split(pts, cuts) if len(p) >= 2]


def hatch_paths(area, spacing: float, angle_deg: float, *, min_length: float = 0.0,
                max_gap: float | None = None) -> list[np.ndarray]:
    """The hatch of ``area`` as zigzag polylines (see ``connect``)."""
    seg, line_idx = hatch(area, spacing, angle_deg, min_length=min_length, return_lines=True)
    return connect(seg, line_idx, area, 3.0 * spacing if max_gap is None else max_gap)


def skin_lines(area, width: float, layer_number: int) -> list[np.ndarray]:
    """Solid (100 %) rectilinear skin, 45 / -45 degrees alternating, as
    zigzag polylines."""
    angle = 45.0 if layer_number % 2 == 0 else -45.0
    return hatch_paths(area, width, angle, min_length=MIN_SEGMENT * width)


def sparse_lines(area, width: float, density: float, pattern: str, base_angle: float,
                 layer_number: int) -> list[np.ndarray]:
    """Sparse infill at ``density`` (0..1) of ``pattern`` (rectilinear | grid),
    as zigzag polylines."""
    if density <= 0:
        return []
    density = min(density, 1.0)
    if pattern == "grid":
        spacing = 2.0 * width / density
        return (hatch_paths(area, spacing, base_angle, min_length=MIN_SEGMENT * width)
                + hatch_paths(area, spacing, base_angle + 90.0, min_length=MIN_SEGMENT * width))
    if pattern != "rectilinear":
        from ..errors import QR3DError
        raise QR3DError(None, "process.infill_pattern",
                        f"must be 'rectilinear' or 'grid', not {pattern!r}")
    angle = base_angle + (90.0 if layer_number % 2 else 0.0)
    return hatch_paths(area, width / density, angle, min_length=MIN_SEGMENT * width)
