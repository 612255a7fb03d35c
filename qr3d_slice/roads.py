"""Extruded roads read back from G-code, and the top view they print.

``read_roads(text)`` turns every extruding G0/G1 move of a Marlin G-code
file into one road (a straight segment) in MACHINE coordinates, with its
nozzle height ``z`` (the top of the road), its layer thickness ``height``,
its width recovered from the filament it pushes, its ``;LAYER:`` number and
its ``;TYPE:`` feature.  ``;PLACEMENT: dx dy dz`` (machine = part + d) is
returned too.

Width: a road of width w, height h and length L pushes
``E = w h L / (pi d^2 / 4) * flow`` mm of filament of diameter d, so
``w = E A / (h L) / flow``.  The layer thickness h of a layer is its z minus
the previous layer's z; for the part's first layer (``;LAYER:0``) above a
raft the air gap is not material, so h is measured from the part's bottom,
the placement's dz (= raft top + gap); the first layer of all is measured
from the bed (z = 0).

``top_height(roads, x0, y0, dx, nx, ny)`` rasterises the roads seen from
above: each road is a capsule (its segment swept by a disc of its width) at
its z; a sample takes the highest z of the capsules covering it, NaN where
none does.

The parse is vectorised: one C-level regular-expression scan per G-code
word over the whole text, aligned line by line, then numpy cumulative sums
and forward fills for the modal state (position, E, layer, type): each
axis is its last absolute value (G0/G1 in absolute mode, G92, G28) plus the
relative steps since.  It follows G0/G1 X Y Z E, G92, G28, G90/G91 (all
axes) and M82/M83 (E).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np


FILAMENT_MM = 1.75
FLOW = 1.0
MIN_E = 1e-9      # mm of filament: less is not an extrusion
MIN_LEN = 1e-9    # mm: a move shorter than this is not a road

_COMMENT = re.compile(r";[^\n]*")
_CMD = re.compile(r"^[ \t]*([GMT]\d+)?[^\n]*$", re.M)
_LAYER = re.compile(r"^[ \t]*(?:;LAYER:[ \t]*([-+]?\d+))?[^\n]*$", re.M)
_TYPE = re.compile(r"^[ \t]*(?:;TYPE:[ \t]*([^\n]*?)[ \t]*$)?[^\n]*$", re.M)
_PLACEMENT = re.compile(r"^[ \t]*;PLACEMENT:[ \t]*(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.M)
_WORDS = {c: re.compile(rf"^[^\n{c}]*(?:{c}[ \t]*([-+]?(?:\d+\.?\d*|\.\d+)))?[^\n]*$", re.M)
          for c in "XYZE"}


@dataclass
class Roads:
    """Extruded segments, one per G1 move, machine coordinates (mm)."""

    x0: np.ndarray
    y0: np.ndarray
    x1: np.ndarray
    y1: np.ndarray
    z: np.ndarray          # nozzle height = top of the road
    width: np.ndarray      # from the extrusion
    height: np.ndarray     # layer thickness
    layer: np.ndarray      # ;LAYER: number (int); layers counted from 0 by z when none
    feature: np.ndarray    # ;TYPE: name (str), "" when none
    line: np.ndarray       # 1-based line number of the move
    e: np.ndarray          # filament pushed (mm)
    placement: tuple[float, float, float] | None = None

    _ARRAYS = ("x0", "y0", "x1", "y1", "z", "width", "height", "layer", "feature", "line", "e")

    def __len__(self) -> int:
        return len(self.x0)

    @property
    def length(self) -> np.ndarray:
        return np.hypot(self.x1 - self.x0, self.y1 - self.y0)

    def select(self, mask) -> "Roads":
        """The roads where ``mask`` (bool array or indices) holds."""
        return Roads(*(getattr(self, n)[mask] for n in self._ARRAYS), placement=self.placement)

    def to_part(self) -> "Roads":
        """The same roads in the part's frame (machine - placement)."""
        dx, dy, dz = self.placement or (0.0, 0.0, 0.0)
        kw = {n: getattr(self, n) for n in self._ARRAYS}
        kw.update(x0=self.x0 - dx, x1=self.x1 - dx, y0=self.y0 - dy, y1=self.y1 - dy,
                  z=self.z - dz)
        return Roads(**kw, placement=(0.0, 0.0, 0.0))

    def bounds(self) -> tuple[float, float, float, float]:
        """XY bounds of the roads' capsules: xmin, ymin, xmax, ymax."""
        r = 0.5 * self.width
        return (float(np.minimum(self.x0, self.x1).__sub__(r).min()),
                float(np.minimum(self.y0, self.y1).__sub__(r).min()),
                float(np.maximum(self.x0, self.x1).__add__(r).max()),
                float(np.maximum(self.y0, self.y1).__add__(r).max()))


def _column(pattern: re.Pattern, text: str, n: int) -> list[str]:
    col = pattern.findall(text)
    if len(col) != n:  # pragma: no cover - a pattern that does not match once per line
        raise AssertionError(f"G-code scan out of step: {len(col)} matches for {n} lines")
    return col


def _numbers(col: list[str]) -> np.ndarray:
    """'' -> NaN, else float, vectorised."""
    a = np.asarray(col)
    out = np.full(len(col), np.nan)
    if a.size:
        has = a != ""
        if has.any():
            out[has] = a[has].astype(float)
    return out


def _ffill(values: np.ndarray, defined: np.ndarray, initial: float = np.nan) -> np.ndarray:
    """values[i] where defined[i], else the last defined value before i."""
    idx = np.where(defined, np.arange(len(values)), -1)
    np.maximum.accumulate(idx, out=idx)
    out = np.where(idx >= 0, values[np.maximum(idx, 0)], initial)
    return out


def _before(state: np.ndarray, initial: float = np.nan) -> np.ndarray:
    """The state before each line: ``state`` shifted down by one."""
    return np.concatenate([[initial], state[:-1]])


def read_roads(text: str, *, filament_mm: float = FILAMENT_MM, flow: float = FLOW) -> Roads:
    """Every extruding G1 segment of ``text`` (see the module docstring)."""
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    n = text.count("\n") + 1
    code = _COMMENT.sub("", text).upper()

    cmd = np.asarray(_column(_CMD, code, n))
    move = (cmd == "G1") | (cmd == "G0") | (cmd == "G01") | (cmd == "G00")
    g92 = cmd == "G92"
    g28 = cmd == "G28"
    w = {c: _numbers(_column(p, code, n)) for c, p in _WORDS.items()}

    # modes: G90/G91 set XYZ and E; M82/M83 set E only
    g90, g91 = cmd == "G90", cmd == "G91"
    rel_xyz = _ffill(g91.astype(float), g90 | g91, 0.0) > 0.5
    e_ev = g90 | g91 | (cmd == "M82") | (cmd == "M83")
    rel_e = _ffill((g91 | (cmd == "M83")).astype(float), e_ev, 0.0) > 0.5

    # each axis: the last absolute value (G0/G1 in absolute mode, G92, G28)
    # plus the relative steps since
    pos = {}
    de = np.zeros(n)
    g92_all = g92 & np.isnan(w["X"]) & np.isnan(w["Y"]) & np.isnan(w["Z"]) & np.isnan(w["E"])
    g28_all = g28 & np.isnan(w["X"]) & np.isnan(w["Y"]) & np.isnan(w["Z"])
    for c in "XYZE":
        v = w[c]
        has = ~np.isnan(v)
        rel = rel_e if c == "E" else rel_xyz
        step = np.where(move & has & rel, v, 0.0)
        cs = np.cumsum(step)
        g92c = g92 & (has | g92_all)          # a bare G92 zeroes every axis
        absset = (move & has & ~rel) | g92c
        val = np.where(move & has & ~rel, v, np.where(g92c & has, v, 0.0))
        if c != "E":
            home = g28 & (has | g28_all)
            absset |= home
            val = np.where(home, 0.0, val)
        offset = _ffill(val - cs, absset, 0.0 if c == "E" else np.nan)
        state = offset + cs
        if c == "E":
            de = np.where(move & has, state - _before(state, 0.0), 0.0)
        else:
            pos[c] = state

    xb, yb = _before(pos["X"]), _before(pos["Y"])
    seg_len = np.hypot(pos["X"] - xb, pos["Y"] - yb)
    road = move & (de > MIN_E) & (seg_len > MIN_LEN) & ~np.isnan(seg_len)
    road &= ~(np.isnan(w["X"]) & np.isnan(w["Y"]))
    ri = np.flatnonzero(road)

    # layers and types (comments, on the original text)
    lay_col = np.asarray(_column(_LAYER, text, n))
    lay_def = lay_col != ""
    typ_col = _column(_TYPE, text, n)
    names = sorted({t for t in typ_col if t})
    lookup = {t: k for k, t in enumerate(names)}
    typ_idx = np.fromiter((lookup.get(t, -1) for t in typ_col), dtype=np.int64, count=n) \
        if names else np.full(n, -1)
    typ_def = (typ_idx >= 0) | lay_def          # a new layer starts without a type
    typ_state = _ffill(typ_idx.astype(float), typ_def, -1.0).astype(np.int64)
    feat_names = np.asarray(names + [""])
    feature = feat_names[typ_state[ri]]

    z = pos["Z"][ri]
    if lay_def.any():
        lay_num = np.zeros(n)
        lay_num[lay_def] = lay_col[lay_def].astype(float)
        layer_state = _ffill(lay_num, lay_def, np.nan)[ri]
        layer = np.where(np.isnan(layer_state), -(10 ** 6), layer_state).astype(np.int64)
    else:
        # no layer comments: a new layer wherever the road height changes
        change = np.concatenate([[True], z[1:] != z[:-1]]) if len(z) else np.zeros(0, bool)
        layer = np.cumsum(change) - 1

    m = _PLACEMENT.search(text)
    placement = (float(m.group(1)), float(m.group(2)), float(m.group(3))) if m else None

    height = _layer_heights(layer, z, placement)
    length = seg_len[ri]
    area = math.pi * filament_mm ** 2 / 4
    e = de[ri]
    with np.errstate(divide="ignore", invalid="ignore"):
        width = e * area / (height * length) / flow
    return Roads(x0=xb[ri], y0=yb[ri], x1=pos["X"][ri], y1=pos["Y"][ri], z=z,
                 width=width, height=height, layer=layer, feature=feature,
                 line=ri + 1, e=e, placement=placement)


def _layer_heights(layer: np.ndarray, z: np.ndarray, placement) -> np.ndarray:
    """Layer thickness per road: the layer's z minus the previous layer's
    (the bed's for the first, the part's bottom for ;LAYER:0 after a raft)."""
    if len(layer) == 0:
        return np.zeros(0)
    # layers in print order, each with the z of its first road
    change = np.concatenate([[True], layer[1:] != layer[:-1]])
    starts = np.flatnonzero(change)
    grp = np.cumsum(change) - 1
    lz = z[starts]
    prev = np.concatenate([[0.0], lz[:-1]])
    if placement is not None:
        first_part = (layer[starts] == 0) & (prev < placement[2])
        prev = np.where(first_part, np.maximum(prev, placement[2]), prev)
    h_layer = lz - prev
    h = h_layer[grp]
    # a road off its layer's z (should not happen): thickness from the same base
    off = z != lz[grp]
    if off.any():
        h = np.where(off, z - prev[grp], h)
    return h


# ---------------------------------------------------------------- top view

CHUNK_CELLS = 1_000_000


def top_height(roads: Roads, x0: float, y0: float, dx: float, nx: int, ny: int) -> np.ndarray:
    """Height of the top of the material seen from above, (nx, ny).

    Sample [i, j] is at (x0 + i dx, y0 + j dx) in the roads' frame; its
    value is the highest z of the road capsules covering it (distance to the
    road's segment <= width / 2), NaN where no road does.
    """
    out = np.full(nx * ny, -np.inf)
    ok = np.isfinite(roads.width) & (roads.width > 0)
    ax, ay, bx, by = roads.x0[ok], roads.y0[ok], roads.x1[ok], roads.y1[ok]
    r, zz = 0.5 * roads.width[ok], roads.z[ok]
    # split long roads: the union of the pieces' capsules is the road's
    # capsule, and short pieces keep the bounding boxes tight
    piece = max(4.0 * dx, 5.0 * float(r.max()) if len(r) else 0.0)
    L = np.hypot(bx - ax, by - ay)
    k = np.maximum(np.ceil(L / piece).astype(np.int64), 1)
    if (k > 1).any():
        src = np.repeat(np.arange(len(k)), k)
        t0 = (np.arange(len(src)) - np.repeat(np.cumsum(k) - k, k)) / k[src]
        t1 = t0 + 1.0 / k[src]
        ex, ey = bx - ax, by - ay
        ax, ay, bx, by = (ax[src] + t0 * ex[src], ay[src] + t0 * ey[src],
                          ax[src] + t1 * ex[src], ay[src] + t1 * ey[src])
        r, zz = r[src], zz[src]
    # bounding boxes in sample indices
    i_lo = np.maximum(np.ceil((np.minimum(ax, bx) - r - x0) / dx - 1e-9), 0).astype(np.int64)
    i_hi = np.minimum(np.floor((np.maximum(ax, bx) + r - x0) / dx + 1e-9), nx - 1).astype(np.int64)
    j_lo = np.maximum(np.ceil((np.minimum(ay, by) - r - y0) / dx - 1e-9), 0).astype(np.int64)
    j_hi = np.minimum(np.floor((np.maximum(ay, by) + r - y0) / dx + 1e-9), ny - 1).astype(np.int64)
    ni = np.maximum(i_hi - i_lo + 1, 0)
    nj = np.maximum(j_hi - j_lo + 1, 0)
    # pieces of one bounding-box shape together: a broadcast (pieces, cells)
    # block per shape, no per-cell index arithmetic
    key = ni * (ny + 1) + nj
    live = np.flatnonzero((ni > 0) & (nj > 0))
    order = live[np.argsort(key[live], kind="stable")]
    bounds = np.flatnonzero(np.diff(key[order])) + 1
    for grp in np.split(order, bounds):
        if not len(grp):
            continue
        gi, gj = int(ni[grp[0]]), int(nj[grp[0]])
        oi = np.repeat(np.arange(gi), gj)[None, :]
        oj = np.tile(np.arange(gj), gi)[None, :]
        step = max(1, CHUNK_CELLS // (gi * gj))
        for c0 in range(0, len(grp), step):
            s = grp[c0:c0 + step]
            ii = i_lo[s, None] + oi
            jj = j_lo[s, None] + oj
            sax, say = ax[s, None], ay[s, None]
            exs, eys = bx[s, None] - sax, by[s, None] - say
            ll = exs * exs + eys * eys
            px = (x0 + ii * dx) - sax
            py = (y0 + jj * dx) - say
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(ll > 0, (px * exs + py * eys) / ll, 0.0)
            np.clip(t, 0.0, 1.0, out=t)
            px -= t * exs
            py -= t * eys
            rr = r[s, None]
            inside = px * px + py * py <= rr * rr * (1 + 1e-12)
            flat = (ii * ny + jj)[inside]
            np.maximum.at(out, flat, np.broadcast_to(zz[s, None], inside.shape)[inside])
    out[np.isneginf(out)] = np.nan
    return out.reshape(nx, ny)


__all__ = ["Roads", "read_roads", "top_height"]
