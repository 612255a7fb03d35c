"""Direct slicing: sections of a B-spline solid with horizontal planes.

Each plane is intersected with the B-spline surfaces themselves, not with a
tessellation: contours z(u, v) = h in every patch's parameter domain
(slice_grid.py, marching.py, chords.py), pieces chained into loops (loops.py), loops into shapely
polygons with holes (counter-clockwise outer loops, clockwise holes).

Accuracy.  Every vertex lies on its surface and plane (|z - h| <= 1e-9 mm,
typically 1e-12), a wall vertex of a slab on the boundary curve, and every
chord is within chord_tol (the profile's chord_tol_mm, 1 um by default) of
the true section curve: chords are halved, with the new point on the curve,
until the end tangents say so (chords.chord_ok, accepted at 0.95 x
chord_tol).  The one exception is documented where it is made: where a
marching cell holds two branches of a contour that pass closer than the
grid resolves (a ridge or valley between them lower than chord_tol, as on
the nearly flat floor of a groove), a chord that joins the branches is kept
if it lies within chord_tol of the surface *vertically*; the section is then
that of a surface within chord_tol of the true one.  Anything worse refines
the grid there and slices the plane again, and what still fails is a
SectionWarning, never silent.

Planes exactly at a flat part of the surface (the top of a plateau, the
floor of a groove, the puck's top cap) would give degenerate contours, so
every plane is moved down by EPS_H = 1e-9 mm before slicing: a plane at
the height of a flat top cuts just below it and includes the plateau (the
section is the limit from below: the solid with its top faces).  1e-9 mm is
a thousand times below the chord tolerance.

`Slicer(spec)` does the plane-independent work once (grids, z values,
grid-line coefficients, critical points); `Slicer.sections(zs)` slices all
planes in batches, each batch vectorised across the patches' grids and the
planes.  `section` / `sections` are one-shot conveniences (they build a
Slicer each call: reuse a Slicer for many calls).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon

from ..errors import QR3DError
from ..memo import MISSING, digest
from ..model import SolidSpec
from .chords import arc_midpoints, chord_height_error, chord_ok
from .loops import (
    LINK,
    SectionWarning,
    close_pieces,
    link_terminals,
    order_loops,
    rings_to_polygons,
)
from .marching import CONTOUR, patch_contours
from .slice_grid import SliceGrid, make_grid, with_lines

EPS_H = 1e-9            # planes are moved down by this much (mm): see the module docstring
DEFAULT_CHORD_TOL = 0.001
BATCH_PLANES = 32
GRID_TOL_FACTOR = 20.0  # the grid's chord tolerance (density), x chord_tol
MAX_ROUNDS = 40         # halvings of a chord
REGRID_ROUNDS = 4       # grid refinements where a chord's arc is not found
CHORD_MARGIN = 0.9      # chords are accepted at 0.9 x chord_tol (the estimate is not a bound)


@dataclass(frozen=True)
class Loop:
    """One closed section curve: counter-clockwise around material."""

    xy: np.ndarray          # (n, 2), not repeating the first point
    uv: np.ndarray          # (n, 2) parameters on the patch
    patch: np.ndarray       # (n,) patch index (spec.patches)
    kind: np.ndarray        # (n,) CONTOUR (on the surface) or WALL (a slab's wall)
    link: np.ndarray        # (n,) the chord to the next vertex crosses a patch edge or seam
    closed: bool = True     # False: an open piece from one patch edge to another (open_edges)

    @property
    def area(self) -> float:
        x, y = self.xy[:, 0], self.xy[:, 1]
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


@dataclass(frozen=True)
class LayerContours:
    z: float                # the plane asked for
    h: float                # the plane sliced (z - EPS_H)
    loops: tuple[Loop, ...]


class Slicer:
    """Slices one solid; reuse it for many planes."""

    def __init__(self, spec: SolidSpec, chord_tol: float = DEFAULT_CHORD_TOL, *,
                 grid_tol: float | None = None, min_per_span: int = 3,
                 max_per_span: int = 24, open_edges: bool = False, memo=None):
        """open_edges: the patches are a piece of a larger boundary (a STEP
        part's grooved face): a contour that reaches a patch edge is not
        joined to another, but ends there, an open Loop (closed=False).
        memo (a qr3d_slice.memo.Memo): reuse the grids of patches and the
        contours of plane batches an earlier Slicer had (see `_batch`)."""
        if not chord_tol > 0:
            raise ValueError("chord_tol must be > 0")
        self.spec = spec
        self.open_edges = open_edges
        self.memo = memo
        self.chord_tol = float(chord_tol)
        self.grid_tol = float(grid_tol) if grid_tol is not None else GRID_TOL_FACTOR * self.chord_tol
        # a contour's ends on two patches' shared edge are joined within this;
        # a power of two, so that a part a little larger or deeper grooved (a
        # batch's next code) slices with the same tolerance
        self.link_tol = float(2.0 ** math.ceil(math.log2(max(50.0 * spec.edge_tol, 1e-4))))
        topo = spec.topology if (spec.kind == "slab" or len(spec.patches) > 1) else None
        outer_set = set(topo.outer) if (topo is not None and spec.kind == "slab") else set()
        self._config = digest(self.chord_tol, self.grid_tol, min_per_span, max_per_span,
                              open_edges, spec.kind, spec.base_z, self.link_tol)
        self.grids: list[SliceGrid] = []
        self._patch_keys: list[bytes] = []
        for k, pt in enumerate(spec.patches):
            outer = tuple((4 * k + s) in outer_set for s in range(4))
            sf = pt.surf
            self._patch_keys.append(digest(self._config, k, outer, sf.degree, sf.knots_u,
                                           sf.knots_v, sf.control_points, sf.weights))

            def grid(sf=sf, k=k, outer=outer):
                return make_grid(sf, k, outer, grid_tol=self.grid_tol, chord_tol=self.chord_tol,
                                 min_per_span=min_per_span, max_per_span=max_per_span)
            self.grids.append(grid() if memo is None else
                              memo.get_or("grid", self._patch_keys[k], grid))
        self.zmin = min(g.zmin for g in self.grids)
        self.zmax = max(g.zmax for g in self.grids)
        # each patch's z range by its control net (the surface lies in its
        # convex hull): a plane outside it cannot cut the patch
        self._z_lo = np.array([pt.surf.control_points[..., 2].min() for pt in spec.patches])
        self._z_hi = np.array([pt.surf.control_points[..., 2].max() for pt in spec.patches])
        self.unrefined = 0

    # -- public -----------------------------------------------------------
    def contours(self, zs) -> list[LayerContours]:
        zs = np.atleast_1d(np.asarray(zs, dtype=float))
        if not np.all(np.isfinite(zs)):
            raise ValueError("plane heights must be finite")
        order = np.argsort(zs, kind="stable")
        out: list[LayerContours | None] = [None] * len(zs)
        for idx in self._batches(zs, order):
            for k, lc in zip(idx, self._batch(zs[idx])):
                out[k] = lc
        return out

    def _batches(self, zs: np.ndarray, order: np.ndarray) -> list[np.ndarray]:
        """The planes in batches of at most BATCH_PLANES, upwards, a new batch
        wherever the set of patches a plane can cut changes.  A batch's
        contours then depend on those patches alone, so a patch that changes
        (a code's grooves) changes only the batches of the planes it reaches,
        whatever the planes are sliced with."""
        hs = zs[order] - EPS_H
        cuts = (self._z_lo[None, :] <= hs[:, None]) & (hs[:, None] <= self._z_hi[None, :])
        new = np.ones(len(hs), dtype=bool)
        new[1:] = np.any(cuts[1:] != cuts[:-1], axis=1)
        out = []
        for a, b in zip(np.flatnonzero(new), [*np.flatnonzero(new)[1:], len(hs)]):
            out += [order[s:min(s + BATCH_PLANES, b)] for s in range(a, b, BATCH_PLANES)]
        return out

    def sections(self, zs) -> list[MultiPolygon]:
        return [self.polygons(lc) for lc in self.contours(zs)]

    def section(self, z: float) -> MultiPolygon:
        return self.sections([z])[0]

    def polygons(self, lc: LayerContours) -> MultiPolygon:
        return rings_to_polygons([lp.xy for lp in lc.loops], where=f"at z = {lc.z:g}")

    # -- one batch of planes ------------------------------------------------
    def _batch(self, zb: np.ndarray) -> list[LayerContours]:
        """Slice a batch; where a chord's arc cannot be found (the grid joined
        two branches of the contour in one cell: a feature finer than the
        grid), add grid lines through the chord's middle and slice those
        planes again.  The finer grid is kept for later planes.

        With a memo, a batch is looked up by its planes and, for each patch
        they can cut, the patch and its grid as they are now: a hit gives
        the contours, the finer grids and the warning the batch gave then."""
        if self.memo is None:
            return self._slice_batch(zb)
        hs = zb - EPS_H
        near = np.flatnonzero((self._z_lo <= hs.max()) & (hs.min() <= self._z_hi))
        key = digest(self._config, zb, [(int(k), self._patch_keys[k], self.grids[k].us,
                                         self.grids[k].vs) for k in near])
        hit = self.memo.get("section", key)
        if hit is not MISSING:
            out, grids, warning = hit
            for k, g in grids.items():
                self.grids[k] = g
            if warning:
                self.unrefined += warning[1]
                warnings.warn(warning[0], SectionWarning, stacklevel=4)
            return out
        before = list(self.grids)
        unrefined = self.unrefined
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always", SectionWarning)
            out = self._slice_batch(zb)
        text = next((str(w.message) for w in said if issubclass(w.category, SectionWarning)), None)
        for w in said:       # said again, now that it is recorded
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        grids = {k: g for k, g in enumerate(self.grids) if g is not before[k]}
        self.memo.put("section", key, (out, grids, text and (text, self.unrefined - unrefined)))
        return out

    def _slice_batch(self, zb: np.ndarray) -> list[LayerContours]:
        out, fails = self._batch_once(zb)
        todo = np.arange(len(zb))
        for _ in range(REGRID_ROUNDS):
            if not fails:
                return out
            for k, uv in fails.items():
                self.grids[k] = with_lines(self.grids[k], uv[:, 0], uv[:, 1])
            todo = todo[np.isin(zb[todo], sorted(self._failed_z))]
            redo, fails = self._batch_once(zb[todo])
            for k, lc in zip(todo, redo):
                out[k] = lc
        if not fails:
            return out
        n = sum(len(uv) for uv in fails.values())
        self.unrefined += n
        zs = ", ".join(f"{z:g}" for z in sorted(self._failed_z))
        warnings.warn(f"section at z = {zs}: {n} chord(s) could not be refined to"
                      f" {self.chord_tol:g} mm (no contour point found near their middle,"
                      f" even on a grid refined {REGRID_ROUNDS} times there)",
                      SectionWarning, stacklevel=5)
        return out

    def _batch_once(self, zb: np.ndarray):
        hs = zb - EPS_H
        if self.spec.kind == "slab" and np.any(hs <= self.spec.base_z):
            # below a slab's base there is no material
            live = hs > self.spec.base_z
            out = [LayerContours(float(z), float(h), ()) for z, h in zip(zb, hs)]
            if live.any():
                sub, fails = self._batch_once(zb[live])
                for k, lc in zip(np.flatnonzero(live), sub):
                    out[k] = lc
                return out, fails
            return out, {}
        graphs = [patch_contours(g, hs) for g in self.grids]
        n = [len(gr.succ) for gr in graphs]
        off = np.concatenate([[0], np.cumsum(n)])
        plane = np.concatenate([gr.plane for gr in graphs])
        if len(plane) == 0:
            return [LayerContours(float(z), float(h), ()) for z, h in zip(zb, hs)], {}
        patch = np.concatenate([np.full(len(gr.succ), k) for k, gr in enumerate(graphs)])
        uv = np.concatenate([gr.uv for gr in graphs])
        xyz = np.concatenate([gr.xyz for gr in graphs])
        tan = np.concatenate([gr.tangent for gr in graphs])
        kind = np.concatenate([gr.kind for gr in graphs])
        chord = np.concatenate([gr.chord for gr in graphs])
        box = np.concatenate([gr.box for gr in graphs])
        saddles = np.concatenate([gr.saddles + off[k] for k, gr in enumerate(graphs)])
        succ = np.concatenate([np.where(gr.succ >= 0, gr.succ + off[k], -1)
                               for k, gr in enumerate(graphs)])

        def describe(i, msg):
            pt = self.spec.patches[int(patch[i])]
            x, y = xyz[i, :2]
            return QR3DError(self.spec.file, pt.label, f"section at z = {zb[plane[i]]:g}: {msg},"
                             f" at ({x:.4g}, {y:.4g}), (u, v) = ({uv[i, 0]:.6g}, {uv[i, 1]:.6g})")

        if self.open_edges:
            opened = close_pieces(succ, chord)
        else:
            link_terminals(plane, xyz[:, :2], succ, chord, self.link_tol, describe)
            opened = np.zeros(len(succ), dtype=bool)
        cnt = np.bincount(succ, minlength=len(succ))
        if np.any(succ < 0) or np.any(cnt != 1):
            bad = int(np.flatnonzero(succ < 0)[0]) if np.any(succ < 0) else int(np.flatnonzero(cnt != 1)[0])
            raise describe(bad, "the contour graph is not a set of loops (internal error)")
        lab, rank = order_loops(succ)

        # refine contour chords until each is within chord_tol of its arc
        first = np.flatnonzero(chord == CONTOUR)
        args = (succ, plane, patch, uv, xyz, tan, box, lab, rank, hs)
        new, fails = self._refine(first, *args)
        self._failed_z = set()
        new = self._untangle_saddles(saddles, new, fails, args)
        new = self._drop_tangled(new, fails, args)
        self._failed_z = {float(zb[k]) for k in fails.pop("planes", [])}
        keep = chord != LINK
        after = np.zeros(len(succ), dtype=bool)       # the piece's first node after a join
        after[succ[~keep]] = True
        P = np.concatenate([plane[keep], new[0]])
        Lb = np.concatenate([lab[keep], new[1]])
        # order along a loop: (rank of the grid node, fraction of the chord after it);
        # two keys, as chords halved many times would outrun a float's precision
        K = np.concatenate([rank[keep], new[2]])
        F = np.concatenate([np.zeros(int(keep.sum())), new[6]])
        XY = np.concatenate([xyz[keep, :2], new[3]])
        UV = np.concatenate([uv[keep], new[4]])
        PA = np.concatenate([patch[keep], new[5]])
        KI = np.concatenate([kind[keep], np.full(len(new[0]), CONTOUR, dtype=np.int8)])
        AF = np.concatenate([after[keep], np.zeros(len(new[0]), dtype=bool)])
        OP = np.concatenate([opened[keep], np.zeros(len(new[0]), dtype=bool)])
        o = np.lexsort((F, K, Lb, P))
        P, Lb, XY, UV, PA, KI, AF, OP = P[o], Lb[o], XY[o], UV[o], PA[o], KI[o], AF[o], OP[o]
        brk = np.flatnonzero(np.diff(Lb) != 0) + 1
        starts = np.concatenate([[0], brk])
        ends = np.concatenate([brk, [len(Lb)]])
        per_plane: list[list[Loop]] = [[] for _ in zb]
        for a, b in zip(starts.tolist(), ends.tolist()):
            head = np.flatnonzero(OP[a:b])
            r = -int(head[0]) if len(head) else 0      # an open piece starts at its head
            # axis=0: without it np.roll turns the flattened (n, 2) arrays, and an
            # open piece with an odd head index came out with x and y swapped
            per_plane[int(P[a])].append(Loop(*(np.roll(x[a:b], r, axis=0) for x in (XY, UV, PA, KI)),
                                             np.roll(AF[a:b], r - 1), closed=not len(head)))
        return [LayerContours(float(z), float(h), tuple(lp)) for z, h, lp in zip(zb, hs, per_plane)], fails

    def _untangle_saddles(self, pairs, new, fails, args):
        """A saddle cell holds two pieces of contour; where they pass closer
        than twice the chord tolerance, their chords may cross although the
        curves do not.  Such pairs are refined again at a quarter of the
        tolerance (up to four times), which separates them."""
        succ, plane, patch, uv, xyz = args[:5]
        if not len(pairs):
            return new
        tol = self.chord_tol
        for _ in range(4):
            crossing = self._crossing_pairs(pairs, new, succ, xyz)
            if not len(crossing):
                break
            tol /= 4.0
            redo = crossing.ravel()
            more, f2 = self._refine(redo, *args, tol=tol)
            for k, v in f2.items():
                if k != "planes":
                    fails[k] = np.concatenate([fails[k], v]) if k in fails else v
            drop = np.isin(new[7], redo)
            new = [np.concatenate([x[~drop], y]) for x, y in zip(new, more)]
            pairs = crossing
        return new

    def _drop_tangled(self, new, fails, args):
        """A piece whose refined polyline crosses itself has followed two
        branches of the contour that pass closer than twice the chord
        tolerance inside one cell (split by a ridge or valley too shallow for
        the grid).  It goes back to its straight chord: kept if that lies
        within chord_tol of the surface vertically, else reported (the caller
        refines the grid there)."""
        succ, plane, patch, uv, xyz = args[:5]
        hs = args[9]
        seg, frac, pts = new[7], new[6], new[3]
        if not len(seg):
            return new
        o = np.lexsort((frac, seg))
        seg_s = seg[o]
        useg, start, counts = np.unique(seg_s, return_index=True, return_counts=True)
        g = np.arange(len(useg))
        flat = np.empty((len(seg_s) + 2 * len(useg), 2))
        flat[np.arange(len(seg_s)) + 2 * np.repeat(g, counts) + 1] = pts[o]
        flat[start + 2 * g] = xyz[useg, :2]
        flat[start + counts + 2 * g + 1] = xyz[succ[useg], :2]
        lines = shapely.linestrings(flat, indices=np.repeat(g, counts + 2))
        bad = useg[~shapely.is_simple(lines)]
        if not len(bad):
            return new
        for k in np.unique(patch[bad]):
            b = bad[patch[bad] == k]
            surf = self.grids[int(k)].surf
            steep = chord_height_error(surf, uv[b], uv[succ[b]], hs[plane[b]]) > self.chord_tol
            if steep.any():
                mids = 0.5 * (uv[b[steep]] + uv[succ[b[steep]]])
                fails[int(k)] = np.concatenate([fails[int(k)], mids]) if int(k) in fails else mids
                planes = fails.get("planes", [])
                fails["planes"] = sorted(set(planes) | set(plane[b[steep]].tolist()))
        drop = np.isin(seg, bad)
        return [x[~drop] for x in new]

    @staticmethod
    def _crossing_pairs(pairs, new, succ, xyz):
        """The pairs of pieces (start nodes) whose refined polylines cross."""
        seg, frac, pts = new[7], new[6], new[3]
        lines = []
        for a in pairs.ravel():
            m = np.flatnonzero(seg == a)
            m = m[np.argsort(frac[m])]
            lines.append(np.concatenate([xyz[a:a + 1, :2], pts[m], xyz[succ[a]:succ[a] + 1, :2]]))
        ls = np.array([shapely.LineString(x) for x in lines], dtype=object)
        hit = shapely.intersects(ls[0::2], ls[1::2])
        return pairs[np.asarray(hit, dtype=bool)]

    def _refine(self, first, succ, plane, patch, uv, xyz, tan, box, lab, rank, hs, tol=None):
        """Halve the contour chords that chord_ok does not accept, with the new
        point on the arc (arc_midpoints), until every chord is accepted.

        A chord whose arc is not found in its cell joins two branches that pass
        closer than the grid resolves; it is kept when it lies within chord_tol
        of the surface measured vertically (the branches are split by a ridge or
        a valley lower than that), and otherwise reported as failed (the caller
        refines the grid there)."""
        tol = self.chord_tol if tol is None else tol
        a = first
        b = succ[a]
        # pending chords, by value
        A_xy, B_xy = xyz[a, :2], xyz[b, :2]
        A_t, B_t = tan[a], tan[b]
        A_uv, B_uv = uv[a], uv[b]
        pa, pl, lb, bx = patch[a], plane[a], lab[a], box[a]
        k0 = rank[a]
        sg = a.copy()                               # the segment a chord belongs to
        f0 = np.zeros(len(a))
        w = np.ones(len(a))
        outs = [[] for _ in range(8)]
        failed: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []   # (patch, plane, uv)
        for rnd in range(MAX_ROUNDS + 1):
            if not len(pa):
                break
            ok = chord_ok(A_xy, B_xy, A_t, B_t, CHORD_MARGIN * tol)
            sel = ~ok
            if not sel.any():
                break
            if rnd == MAX_ROUNDS:
                failed.append((pa[sel], pl[sel], 0.5 * (A_uv[sel] + B_uv[sel])))
                break
            A_xy, B_xy, A_t, B_t, A_uv, B_uv = (x[sel] for x in (A_xy, B_xy, A_t, B_t, A_uv, B_uv))
            pa, pl, lb, bx, k0, sg, f0, w = (x[sel] for x in (pa, pl, lb, bx, k0, sg, f0, w))
            M_uv = np.empty_like(A_uv)
            M_xy = np.empty_like(A_xy)
            M_t = np.empty_like(A_t)
            good = np.zeros(len(pa), dtype=bool)
            flat = np.zeros(len(pa), dtype=bool)
            for k in np.unique(pa):
                m = pa == k
                surf = self.grids[int(k)].surf
                muv, r, ru, rv, okp = arc_midpoints(surf, A_uv[m], B_uv[m], A_xy[m], B_xy[m],
                                                    hs[pl[m]], bx[m])
                M_uv[m], M_xy[m] = muv, r[:, :2]
                n = np.cross(ru, rv)
                M_t[m] = np.column_stack([-n[:, 1], n[:, 0]])
                good[m] = okp
                if not okp.all():
                    f = np.flatnonzero(m)[~okp]
                    flat[f] = chord_height_error(surf, A_uv[f], B_uv[f], hs[pl[f]]) <= tol
            lost = ~good & ~flat
            if lost.any():
                failed.append((pa[lost], pl[lost], 0.5 * (A_uv[lost] + B_uv[lost])))
            g = good
            fm = f0[g] + 0.5 * w[g]
            for lst, val in zip(outs, (pl[g], lb[g], k0[g], M_xy[g], M_uv[g], pa[g], fm, sg[g])):
                lst.append(val)
            hw = 0.5 * w[g]
            A_xy, B_xy = np.concatenate([A_xy[g], M_xy[g]]), np.concatenate([M_xy[g], B_xy[g]])
            A_t, B_t = np.concatenate([A_t[g], M_t[g]]), np.concatenate([M_t[g], B_t[g]])
            A_uv, B_uv = np.concatenate([A_uv[g], M_uv[g]]), np.concatenate([M_uv[g], B_uv[g]])
            pa, pl, lb, bx, k0, sg = (np.concatenate([x[g], x[g]]) for x in (pa, pl, lb, bx, k0, sg))
            f0 = np.concatenate([f0[g], fm])
            w = np.concatenate([hw, hw])
        fails: dict = {}
        if failed:
            fp = np.concatenate([f[0] for f in failed])
            fl = np.concatenate([f[1] for f in failed])
            fu = np.concatenate([f[2] for f in failed])
            if len(fp):
                fails = {int(k): fu[fp == k] for k in np.unique(fp)}
                fails["planes"] = np.unique(fl).tolist()
        shapes = [(0,), (0,), (0,), (0, 2), (0, 2), (0,), (0,), (0,)]
        ints = (True, True, True, False, False, True, False, True)
        return [np.concatenate(o) if o else np.zeros(s, dtype=np.int64 if i else float)
                for o, s, i in zip(outs, shapes, ints)], fails


def sections(spec: SolidSpec, zs, chord_tol: float = DEFAULT_CHORD_TOL) -> list[MultiPolygon]:
    """The solid's sections with the planes z = zs (any order): MultiPolygons."""
    return Slicer(spec, chord_tol).sections(zs)


def section(spec: SolidSpec, z: float, chord_tol: float = DEFAULT_CHORD_TOL) -> MultiPolygon:
    """The solid's section with the plane z (a shapely MultiPolygon)."""
    return sections(spec, [z], chord_tol)[0]


def section_contours(spec: SolidSpec, zs, chord_tol: float = DEFAULT_CHORD_TOL) -> list[LayerContours]:
    """The oriented loops (with parameters per vertex) of each plane."""
    return Slicer(spec, chord_tol).contours(zs)
