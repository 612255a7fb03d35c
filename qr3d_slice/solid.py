"""The solid bounded by a part's B-spline surfaces, as a watertight mesh.

A `SolidSpec` (model.py) says how the surfaces make a solid (the part format's two
kinds): a *slab* is the volume between the plane z = base_z and one surface
(or the patches that tile it), walled by vertical faces through the
surface's boundary curve; a *closed* solid is bounded by all its surfaces,
which meet along shared edges (seams and poles allowed).

`build_solid` tessellates every patch on its knot-aligned adaptive grid
(tessellate.adaptive_params, so the chord error is within `tol`) and stitches
the patches into one mesh that is watertight by construction:

* every patch edge is matched with the edges it shares (its *partners*: the
  other side of a seam, the neighbouring surface, or -- where a coarse patch
  edge meets several fine ones, as around the QR code's middle patch -- all
  of them);
* every edge is sampled at the union of its own grid parameters and its
  partners' samples projected onto it, so both sides of a shared edge carry
  the same points; the boundary cells of a patch that receive extra points
  are fanned from their centre, so there is no T-junction;
* boundary samples closer than 1e-6 x the bounding-box diagonal (the part
  format's edge tolerance) are welded into one vertex; a pole (an edge
  collapsed to a point) welds into a single vertex and its degenerate
  triangles are dropped.

Nothing is repaired silently: an edge that meets nothing on a closed solid,
edges that meet only in part, or a mesh that manifold3d does not accept as
an oriented 2-manifold with positive volume are QR3DErrors that name the
surface, the edge and a point on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .bspline import BSplineSurface
from .errors import QR3DError
from .model import SolidSpec
from .tessellate import adaptive_params
from .topology import Edge, EdgeTopology

DEFAULT_TOL_MM = 0.01       # default chord tolerance of a solid for export


# ---------------------------------------------------------------- the mesh

@dataclass(frozen=True)
class TriMesh:
    vertices: np.ndarray    # (N, 3) float64
    faces: np.ndarray       # (F, 3) int64, counter-clockwise seen from outside


@dataclass(frozen=True, eq=False)
class Solid:
    spec: SolidSpec | None     # None for a STEP part's B-rep
    mesh: TriMesh
    manifold: object        # manifold3d.Manifold
    volume: float           # mm^3 (manifold3d's, of the float32 vertices)
    bbox: tuple[np.ndarray, np.ndarray]
    tol: float


def _weld(points: np.ndarray, tol: float) -> np.ndarray:
    """Cluster label per point: points within tol (transitively) share one."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    return lab


@dataclass
class _PatchMesh:
    us: np.ndarray
    vs: np.ndarray
    grid: np.ndarray                    # (nu, nv, 3)
    side_t: list[np.ndarray] = field(default_factory=list)      # final samples per side, rising
    side_own: list[np.ndarray] = field(default_factory=list)    # mask: sample is a grid node
    side_vid: list[np.ndarray] = field(default_factory=list)    # welded vertex id per sample


def _own_side_params(pm: _PatchMesh, side: int) -> np.ndarray:
    return pm.us if side in (0, 2) else pm.vs


def _side_grid_nodes(nu: int, nv: int, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid indices (i, j) of a side's nodes in rising running parameter."""
    if side == 0:
        return np.arange(nu), np.zeros(nu, dtype=int)
    if side == 1:
        return np.full(nv, nu - 1), np.arange(nv)
    if side == 2:
        return np.arange(nu), np.full(nu, nv - 1)
    return np.zeros(nv, dtype=int), np.arange(nv)


def build_solid(spec: SolidSpec, tol: float = DEFAULT_TOL_MM) -> Solid:
    """Tessellate the solid within chord tolerance tol (mm) and check it.

    Raises QR3DError naming the defect and where it is when the surfaces do
    not make a closed, outward-oriented 2-manifold.
    """

    if not tol > 0:
        raise ValueError("tol must be > 0")
    topo = spec.topology
    edges = topo.edges
    weld_tol = 2.0 * spec.edge_tol
    if spec.kind == "closed" and topo.outer:
        e = edges[topo.outer[0]]
        p = e.pts[len(e.pts) // 2]
        more = len(topo.outer) - 1
        raise QR3DError(spec.file, e.label,
                        f"its {e.name} is an open boundary: it meets no other edge within"
                        f" {spec.edge_tol:.3g} mm (1e-6 x the bounding-box diagonal), e.g. at"
                        f" ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}); the solid is not closed"
                        + (f" ({more} more open edge(s))" if more else ""))

    # 1. grids
    pms: list[_PatchMesh] = []
    for pt in spec.patches:
        us = adaptive_params(pt.surf, tol, 0)
        vs = adaptive_params(pt.surf, tol, 1)
        pms.append(_PatchMesh(us, vs, pt.surf.grid(us, vs)))

    # 2. side samples: own grid parameters plus the partners' samples projected
    imported: dict[int, list[np.ndarray]] = {}
    for group in topo.groups:
        own_pts = {i: _edge_points(edges[i], pms[edges[i].patch]) for i in group}
        for i in group:
            for j in group:
                if j == i:
                    continue
                d, t = edges[i].project(own_pts[j])
                imported.setdefault(i, []).append(t[d <= weld_tol])
    for k, pm in enumerate(pms):
        for side in range(4):
            ei = 4 * k + side
            own = _own_side_params(pm, side)
            extra = np.concatenate(imported.get(ei, [np.zeros(0)]))
            t = np.concatenate([own, extra])
            is_own = np.concatenate([np.ones(len(own), bool), np.zeros(len(extra), bool)])
            order = np.lexsort((~is_own, t))
            t, is_own = t[order], is_own[order]
            if len(extra):
                t, is_own = _dedupe(edges[ei], t, is_own, weld_tol)
            pm.side_t.append(t)
            pm.side_own.append(is_own)

    # 3. vertices: interior grid nodes, then side samples (welded)
    verts: list[np.ndarray] = []
    n_vert = 0
    grid_ids: list[np.ndarray] = []
    for pm in pms:
        nu, nv = len(pm.us), len(pm.vs)
        ids = np.full((nu, nv), -1, dtype=np.int64)
        inner = pm.grid[1:-1, 1:-1].reshape(-1, 3)
        if len(inner):
            ids[1:-1, 1:-1] = n_vert + np.arange(len(inner)).reshape(nu - 2, nv - 2)
        verts.append(inner)
        n_vert += len(inner)
        grid_ids.append(ids)
    side_pts, side_owner = [], []
    for k, pm in enumerate(pms):
        for side in range(4):
            e = edges[4 * k + side]
            pts = e.points(pm.side_t[side])
            side_pts.append(pts)
            side_owner.append(np.full(len(pts), 4 * k + side))
    all_side = np.concatenate(side_pts)
    lab = _weld(all_side, weld_tol)
    uniq, first, inv = np.unique(lab, return_index=True, return_inverse=True)
    verts.append(all_side[first])
    side_base = n_vert
    n_vert += len(uniq)
    pos = 0
    for k, pm in enumerate(pms):
        nu, nv = len(pm.us), len(pm.vs)
        for side in range(4):
            m = len(pm.side_t[side])
            vid = side_base + inv[pos:pos + m]
            pos += m
            pm.side_vid.append(vid)
            gi, gj = _side_grid_nodes(nu, nv, side)
            grid_ids[k][gi, gj] = vid[pm.side_own[side]]

    # 4. triangles per patch; cells with extra side samples are fanned from their centre
    faces: list[np.ndarray] = []
    face_src: list[np.ndarray] = []
    for k, pm in enumerate(pms):
        surf = spec.patches[k].surf
        f, centres = _patch_triangles(pm, grid_ids[k], surf, n_vert)
        if len(centres):
            verts.append(centres)
            n_vert += len(centres)
        faces.append(f)
        face_src.append(np.full(len(f), k))
    vertices = np.concatenate(verts)

    # 5. a slab's walls and base
    if spec.kind == "slab":
        loops = _outer_loops(spec, topo, pms)
        wf, bottom = _walls_and_base(vertices, loops, spec.base_z, n_vert, spec)
        vertices = np.concatenate([vertices, bottom])
        n_vert = len(vertices)
        faces.append(wf)
        face_src.append(np.full(len(wf), -1))
    F = np.concatenate(faces).astype(np.int64)
    src = np.concatenate(face_src)
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    F, src = F[keep], src[keep]
    # drop vertices that no face uses (the welded-away side duplicates)
    used = np.zeros(len(vertices), dtype=bool)
    used[F.ravel()] = True
    remap = np.cumsum(used) - 1
    vertices = vertices[used]
    F = remap[F]

    man, problem = _manifold(vertices, F)
    if problem is not None:
        # say where: an open or doubled mesh edge, and the patch it belongs to
        _check_closed_mesh(spec, vertices, F, src)
        raise QR3DError(spec.file, "surfaces", f"the tessellated solid is not a closed"
                        f" 2-manifold (manifold3d: {problem})")
    volume = float(man.volume())     # signed: negative if the faces point inwards
    if not volume > 0:
        raise QR3DError(spec.file, spec.labels[0] if len(spec.labels) == 1 else "surfaces",
                        f"the solid's signed volume is {volume:.4g} mm^3: r_u x r_v points into"
                        " the solid (reverse u or v of the surfaces)")
    return Solid(spec, TriMesh(vertices, F), man, volume,
                 (vertices.min(axis=0), vertices.max(axis=0)), tol)


def _manifold(vertices: np.ndarray, F: np.ndarray):
    """(manifold3d.Manifold, None) or (None, what manifold3d says is wrong)."""
    import manifold3d
    mesh = manifold3d.Mesh(vert_properties=np.ascontiguousarray(vertices, dtype=np.float32),
                           tri_verts=np.ascontiguousarray(F, dtype=np.uint32))
    try:
        man = manifold3d.Manifold(mesh)
        status = man.status()
        return man, None if status == manifold3d.Error.NoError else f"status {status.name}"
    except Exception as exc:  # ManifoldError
        return None, str(exc)


def brep_solid(step, tol: float = DEFAULT_TOL_MM) -> Solid:
    """The solid of a STEP part (model.StepSolid) as a watertight mesh
    within tol of its faces (Open CASCADE's mesher), validated by manifold3d
    as a surface solid's is."""
    from .brep import triangles

    vertices, F, src = triangles(step.brep, tol)
    label = _weld(vertices, min(1e-6, 0.01 * tol))      # faces share their edges' points
    first = np.full(label.max() + 1, -1)
    first[label[::-1]] = np.arange(len(label))[::-1]
    keep = np.unique(first[label])
    remap = np.searchsorted(keep, first[label])
    vertices, F = vertices[keep], remap[F]
    ok = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    F, src = F[ok], src[ok]
    man, problem = _manifold(vertices, F)
    if problem is not None:
        raise QR3DError(step.file, "step", f"the meshed solid is not a closed 2-manifold "
                        f"(manifold3d: {problem})")
    volume = float(man.volume())
    if not volume > 0:
        raise QR3DError(step.file, "step", f"the meshed solid's volume is {volume:.4g} mm^3")
    return Solid(None, TriMesh(vertices, F), man, volume,
                 (vertices.min(axis=0), vertices.max(axis=0)), tol)


def _edge_points(e: Edge, pm: _PatchMesh) -> np.ndarray:
    return pm.grid[_side_grid_nodes(len(pm.us), len(pm.vs), e.side)]


def _dedupe(e: Edge, t: np.ndarray, own: np.ndarray, tol: float):
    """Drop imported samples within tol of the previous kept one (own ones stay)."""
    pts = e.points(t)
    keep = np.ones(len(t), dtype=bool)
    last = 0
    for k in range(1, len(t)):
        if np.linalg.norm(pts[k] - pts[last]) <= tol:
            if not own[k]:
                keep[k] = False
                continue
            if not own[last]:
                keep[last] = False
        last = k
    return t[keep], own[keep]


def _patch_triangles(pm: _PatchMesh, ids: np.ndarray, surf: BSplineSurface,
                     first_new: int) -> tuple[np.ndarray, np.ndarray]:
    nu, nv = len(pm.us), len(pm.vs)
    # extra (non-grid) samples per boundary cell: key (i, j) -> list of vertex ids, CCW
    fan: dict[tuple[int, int], list[list[int]]] = {}
    for side in range(4):
        t, own, vid = pm.side_t[side], pm.side_own[side], pm.side_vid[side]
        grid_t = _own_side_params(pm, side)
        extra = np.flatnonzero(~own)
        if not len(extra):
            continue
        cell = np.clip(np.searchsorted(grid_t, t[extra], side="right") - 1, 0, len(grid_t) - 2)
        for c in np.unique(cell):
            sel = vid[extra[cell == c]]          # rising running parameter
            c = int(c)
            key = {0: (c, 0), 1: (nu - 2, c), 2: (c, nv - 2), 3: (0, c)}[side]
            lists = fan.setdefault(key, [[], [], [], []])
            lists[side] = list(sel if side in (0, 1) else sel[::-1])
    mask = np.ones((nu - 1, nv - 1), dtype=bool)
    for (i, j) in fan:
        mask[i, j] = False
    a, b = ids[:-1, :-1][mask], ids[1:, :-1][mask]
    c, d = ids[1:, 1:][mask], ids[:-1, 1:][mask]
    tris = [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
    centres = []
    for n, ((i, j), lists) in enumerate(sorted(fan.items())):
        ring = ([ids[i, j]] + lists[0] + [ids[i + 1, j]] + lists[1] + [ids[i + 1, j + 1]]
                + lists[2] + [ids[i, j + 1]] + lists[3])
        cid = first_new + n
        uc = 0.5 * (pm.us[i] + pm.us[i + 1])
        vc = 0.5 * (pm.vs[j] + pm.vs[j + 1])
        centres.append(surf.evaluate(uc, vc)[0])
        r = np.array(ring)
        tris.append(np.column_stack([np.full(len(r), cid), r, np.roll(r, -1)]))
    return np.concatenate(tris), np.array(centres).reshape(-1, 3)


def _outer_loops(spec: SolidSpec, topo: EdgeTopology, pms: list[_PatchMesh]) -> list[np.ndarray]:
    """A slab's outer boundary: loops of vertex ids, counter-clockwise from above."""
    chains = {}
    for ei in topo.outer:
        e = topo.edges[ei]
        vid = pms[e.patch].side_vid[e.side]
        vid = vid if e.side in (0, 1) else vid[::-1]
        # collapse repeats (welded neighbours)
        keep = np.ones(len(vid), dtype=bool)
        keep[1:] = vid[1:] != vid[:-1]
        vid = vid[keep]
        if len(vid) < 2:
            continue
        if int(vid[0]) in chains:
            raise QR3DError(spec.file, e.label, f"its {e.name}: the slab's boundary passes the"
                            " same point twice (the footprint is not one-to-one)")
        chains[int(vid[0])] = (ei, vid)
    loops = []
    while chains:
        start, (ei, vid) = next(iter(chains.items()))
        del chains[start]
        loop = [vid[:-1]]
        end = int(vid[-1])
        while end != start:
            if end not in chains:
                e = topo.edges[ei]
                raise QR3DError(spec.file, e.label, f"its {e.name}: the slab's outer boundary"
                                " does not close (an edge ends where no other boundary edge"
                                " starts)")
            ei, vid = chains.pop(end)
            loop.append(vid[:-1])
            end = int(vid[-1])
        loops.append(np.concatenate(loop))
    return loops


def _walls_and_base(vertices: np.ndarray, loops: list[np.ndarray], base_z: float,
                    first_new: int, spec: SolidSpec) -> tuple[np.ndarray, np.ndarray]:
    import manifold3d

    bottoms, tris = [], []
    n = first_new
    polys = []
    for loop in loops:
        top = vertices[loop]
        if np.any(top[:, 2] <= base_z):
            k = int(np.argmin(top[:, 2]))
            p = top[k]
            raise QR3DError(spec.file, spec.labels[0], f"must lie strictly above base_z ="
                            f" {base_z:g}: its boundary reaches z = {p[2]:.4g} at"
                            f" ({p[0]:.4g}, {p[1]:.4g})")
        bot = np.column_stack([top[:, :2], np.full(len(top), base_z)])
        bid = n + np.arange(len(loop))
        n += len(loop)
        a, b = loop, np.roll(loop, -1)
        a2, b2 = bid, np.roll(bid, -1)
        tris += [np.column_stack([a2, b2, b]), np.column_stack([a2, b, a])]
        bottoms.append(bot)
        polys.append((top[:, :2], bid))
    # the base: one triangulation of all loops (holes wind clockwise), facing down
    tri = manifold3d.triangulate([p for p, _ in polys])
    ids = np.concatenate([b for _, b in polys])
    tri = ids[np.asarray(tri, dtype=np.int64)]
    tris.append(tri[:, ::-1])
    return np.concatenate(tris), np.concatenate(bottoms)


def _check_closed_mesh(spec: SolidSpec, v: np.ndarray, f: np.ndarray, src: np.ndarray) -> None:
    """Every directed edge once, and its reverse once: closed and oriented."""
    n = len(v)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    tri = np.tile(np.arange(len(f)), 3)
    key = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    uk, cnt = np.unique(key, return_counts=True)
    dup = uk[cnt > 1]
    pos = np.searchsorted(uk, rev)
    pos = np.clip(pos, 0, len(uk) - 1)
    missing = uk[pos] != rev
    if len(dup) == 0 and not missing.any():
        return
    if len(dup):
        k = int(np.flatnonzero(key == dup[0])[0])
        what = "is used twice in the same direction (a fold or a flipped patch)"
    else:
        k = int(np.flatnonzero(missing)[0])
        what = "has no neighbour on the other side (an open boundary)"
    p = 0.5 * (v[e[k, 0]] + v[e[k, 1]])
    s = int(src[tri[k]])
    where = spec.patches[s].label if s >= 0 else f"{spec.labels[0]} (wall or base)"
    raise QR3DError(spec.file, where, f"the tessellated solid is not watertight: a mesh edge"
                    f" at ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) {what}"
                    f" ({int(missing.sum())} open, {len(dup)} doubled edge(s))")
