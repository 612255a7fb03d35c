"""Assemble every layer's roads, in print order, with their travels.

    layers (from the slicer)
      -> perimeters.generate_perimeters  walls, gap fill, infill area (per island)
      -> skin.split_layer                solid / sparse split of each infill area
      -> infill.skin_lines / sparse_lines zigzag hatch polylines
      -> raft.build_raft / build_skirt
      -> paths.order_paths / with_travels print order, travels, retraction
      -> PrintPlan                        for gcode.write_gcode

Within a layer the islands are visited nearest-first; within an island the
order is: outer walls, inner walls (outside in: the grooves' edges are laid
first, against nothing, so they come out where they were designed), the
concentric loops of narrow parts, gap fill, skin (an outline loop, then
zigzag lines), sparse infill -- each group nearest-neighbour ordered.

Every road's near-collinear points are merged (``paths.simplify_paths``,
5 um).  The walls' seams line up (``paths.place_seams``: each loop's point
nearest a target): on the first layer the target is behind the part (the
rear of every loop), on each further layer behind the seam of the previous
layer's longest outer wall, so a seam follows its outline up the part and
does not jump between two near-equal rear points.  No seam is inside ``avoid`` -- the QR
code's square grown by ``SEAM_MARGIN`` -- where the loop leaves it.  Travels are combed inside
the outer walls' centrelines, else along the region's edge
(``paths.with_travels``): only those that cross air retract.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
import shapely
from shapely.geometry import MultiPolygon

from ..errors import QR3DError
from ..memo import MISSING, digest
from ..parallel import as_done
from . import paths
from .infill import skin_lines, sparse_lines
from .layer import (Feature, Layer, LayerToolpaths, PrintPlan, Road, as_multipolygon,
                    polygons)
from .perimeters import MITRE, Perimeters, disjoint_union, generate_perimeters
from .raft import build_raft, build_skirt, raft_height
from .skin import split_layer

REGION_TOLERANCE = 0.005  # mm the slicer's regions are simplified by (1/80 road)
INFILL_OVERLAP = 0.15   # x road width: sparse infill reaches this far into the wall around it
SKIN_OVERLAP = 0.3      # x road width: skin lines reach this far into the skin's outline
                        # (their round ends leave notches along the edge otherwise)
SKIN_WALLS = 1          # loops around each skin area (Cura's "extra skin wall count")
SEAM_MARGIN = 2.0       # mm the area kept free of seams reaches beyond ``avoid``


def feature_speed(feature: Feature, profile, first_layer: bool) -> float:
    """Print speed (mm/s) of a road of ``feature``."""
    p = profile.process
    if first_layer:
        return p.first_layer_speed_mm_s
    return {
        Feature.WALL_OUTER: p.outer_perimeter_speed_mm_s,
        Feature.WALL_INNER: p.perimeter_speed_mm_s,
        Feature.GAP_FILL: p.perimeter_speed_mm_s,
        Feature.SKIN: p.print_speed_mm_s,
        Feature.FILL: p.infill_speed_mm_s,
        Feature.SUPPORT: p.print_speed_mm_s,
        Feature.SKIRT: p.first_layer_speed_mm_s,
    }[feature]


def prepare_region(region) -> MultiPolygon:
    """The slicer's region, valid, simplified by ``REGION_TOLERANCE``.

    The direct slicer follows the surfaces to 1 um; toolpaths need a
    fraction of a road width, and every offset below costs per vertex."""
    region = as_multipolygon(region, repair=True)
    if region.is_empty:
        return region
    # Douglas-Peucker is fast; the topology-preserving variant is the
    # fallback for the rare case where it makes a ring cross itself
    simple = shapely.simplify(region, REGION_TOLERANCE, preserve_topology=False)
    if not simple.is_valid or abs(simple.area - region.area) > 1e-3 * region.area:
        simple = shapely.simplify(region, REGION_TOLERANCE, preserve_topology=True)
    return as_multipolygon(simple, repair=True)


def check_layers(layers: Sequence[Layer]) -> None:
    if not layers:
        raise QR3DError(None, "$", "nothing to print: the slicer gave no layers")
    prev = None
    for k, layer in enumerate(layers):
        if not (layer.height > 0 and np.isfinite(layer.z)):
            raise QR3DError(None, f"layers[{k}]", f"bad layer: z={layer.z!r}, height={layer.height!r}")
        if prev is not None and layer.z <= prev + 1e-9:
            raise QR3DError(None, f"layers[{k}]",
                            f"layers must go up: z={layer.z:g} after z={prev:g}")
        prev = layer.z


# A group of roads of one kind, before their order: (feature, polylines,
# widths -- one per polyline, a float or per-segment widths --, closed,
# seams: loops that start at their seams)
Group = tuple[Feature, list, list, bool, bool]


def island_groups(per: Perimeters, solid: MultiPolygon, sparse: MultiPolygon, *,
                  width: float, profile, layer_number: int) -> list[Group]:
    """The road groups of one island in print order, simplified: all that
    does not depend on where the nozzle is (so a worker finds them with the
    layer's walls; only their seams and order wait for the previous layer)."""
    p = profile.process
    w = width
    out: list[Group] = []

    def group(feature: Feature, polylines, widths, closed: bool, seams: bool = False):
        if not polylines:
            return
        if not any(np.ndim(wd) for wd in widths):    # gap fill is as simple as its widths allow
            polylines = paths.simplify_paths(polylines, closed)
        out.append((feature, list(polylines), list(widths), closed, seams))

    for depth, loops in enumerate(per.walls):
        feature = Feature.WALL_OUTER if depth == 0 else Feature.WALL_INNER
        group(feature, list(loops), [w] * len(loops), True, seams=True)
    if per.narrow_loops:
        group(Feature.WALL_INNER, list(per.narrow_loops), [w] * len(per.narrow_loops), True)
    if per.gap_fill:
        group(Feature.GAP_FILL, [xy for xy, _ in per.gap_fill], [wd for _, wd in per.gap_fill], False)
    for feature, area in ((Feature.SKIN, solid), (Feature.FILL, sparse)):
        area = as_multipolygon(area)
        if area.is_empty:
            continue
        if feature is Feature.SKIN:
            # an outline first (it fills the corners and edges that the round
            # ends of hatch lines leave notched); parts too narrow to hatch
            # are filled concentrically, like the island's own narrow parts
            sk = generate_perimeters(area, w, SKIN_WALLS)
            loops = [loop for depth in sk.walls for loop in depth] + list(sk.narrow_loops)
            group(feature, loops, [w] * len(loops), True)
            if sk.gap_fill:
                group(Feature.GAP_FILL, [xy for xy, _ in sk.gap_fill],
                      [wd for _, wd in sk.gap_fill], False)
            area = sk.infill_area
            if area.is_empty:
                continue
        overlap = SKIN_OVERLAP if feature is Feature.SKIN else INFILL_OVERLAP
        clip = as_multipolygon(area.buffer(-(0.5 - overlap) * w, **MITRE))
        if feature is Feature.SKIN:
            segs = skin_lines(clip, w, layer_number)
        else:
            segs = sparse_lines(clip, w, p.infill_density, p.infill_pattern,
                                p.infill_angle_deg, layer_number)
        group(feature, list(segs), [w] * len(segs), False)
    return out


def _island_roads(groups: Sequence[Group], *, profile, height: float, first_layer: bool,
                  start, seam_at=None, avoid=None) -> tuple[list[Road], np.ndarray]:
    """The roads of one island's groups in print order, and where they end."""
    pos = np.asarray(start, dtype=float)
    out: list[Road] = []
    for feature, polylines, widths, closed, seams in groups:
        speed = feature_speed(feature, profile, first_layer)
        fixed = None
        if seams and closed and seam_at is not None:
            polylines = paths.place_seams(polylines, seam_at, avoid, SEAM_MARGIN)
            fixed = [True] * len(polylines)
        roads = []
        for xy, wd in zip(polylines, widths):
            if np.ndim(wd):
                roads.append(Road(xy, float(np.max(wd)), height, feature, speed, closed, wd))
            else:
                roads.append(Road(xy, float(wd), height, feature, speed, closed))
        ordered, pos = paths.order_roads(roads, pos, fixed)
        out.extend(ordered)
    return out, pos


@dataclass(frozen=True, eq=False)
class LayerWork:
    """What a layer's toolpaths are made of before their order: its walls
    (per island), its road groups (per island, see ``island_groups``) and
    the area travels comb through."""
    perims: list[Perimeters]
    groups: list[list[Group]]
    comb: MultiPolygon

    def cost(self) -> int:
        """Points to order and comb: what building the layer costs."""
        return sum(len(xy) for isl in self.groups for g in isl for xy in g[1])


def plan_layer(region: MultiPolygon, perims: list[Perimeters] | None, solid_sparse, *,
               profile, number: int) -> LayerWork:
    """A layer's ``LayerWork`` from its prepared region, its walls (None:
    found here) and its split: a (solid, sparse) pair, or a function of the
    layer's infill area giving it."""
    p = profile.process
    w = p.road_width_mm
    if perims is None:
        perims = _region_perimeters(region, width=w, count=p.perimeters)
    if callable(solid_sparse):
        solid_sparse = solid_sparse(disjoint_union([pp.infill_area for pp in perims]))
    solid, sparse = solid_sparse
    groups = []
    for isl, per in zip(polygons(region), perims):
        s_k = solid.intersection(isl) if not solid.is_empty else solid
        f_k = sparse.intersection(isl) if not sparse.is_empty else sparse
        groups.append(island_groups(per, s_k, f_k, width=w, profile=profile, layer_number=number))
    return LayerWork(perims, groups, disjoint_union([per.comb_area for per in perims]))


def build_layer(layer: Layer, work: LayerWork, profile, start, *, number: int | None = None,
                region: MultiPolygon | None = None,
                extra_first: Sequence[Road] = (), seam_at=None,
                avoid=None) -> tuple[LayerToolpaths, np.ndarray]:
    """One part layer's toolpaths (islands nearest-first) and its end position.

    ``number``: the layer's place in the part (0 = first, printed at the
    first-layer speed); defaults to ``layer.index``.  ``seam_at``: where the
    walls' seams go (``paths.seam_target``; None: wherever the walls are
    entered); ``avoid``: no seam there where a loop can have it elsewhere."""
    number = layer.index if number is None else number
    first = number == 0
    region = prepare_region(layer.region) if region is None else region
    pos = np.asarray(start, dtype=float)
    roads: list[Road] = []
    if extra_first:  # the skirt
        roads, pos = paths.order_roads(extra_first, pos)
    islands = polygons(region)
    entries = [np.asarray(isl.exterior.coords)[:-1] for isl in islands]
    for k in paths.order_islands(entries, pos):
        r, pos = _island_roads(work.groups[k], profile=profile, height=layer.height,
                               first_layer=first, start=pos, seam_at=seam_at, avoid=avoid)
        roads += r
    p = profile.process
    moves = paths.with_travels(roads, region, start, retract_min=p.retract_min_travel_mm,
                               z_hop=p.z_hop_mm, comb=[work.comb, region])
    return LayerToolpaths(number, layer.z, layer.height, tuple(moves), region), pos


RUN_LAYERS = 24     # layers a worker builds in a row (see build_toolpaths)


@dataclass(frozen=True)
class _Plans:
    """What every layer's ``plan_layer`` needs (reaches the workers by the fork)."""
    regions: list
    wkb: list
    covers: dict            # the skin's window covers, as found (each process its own)
    perims: list            # known walls (a memo's), else None
    profile: object
    keep_walls: bool = False    # hand the walls back (for a memo): else they stay in the worker


def _plan_one(job: _Plans, i: int) -> LayerWork:
    p = job.profile.process
    split = partial(split_layer, job.regions, job.wkb, i, top_layers=p.top_layers,
                    bottom_layers=p.bottom_layers, width=p.road_width_mm, covers=job.covers)
    work = plan_layer(job.regions[i], job.perims[i], split, profile=job.profile, number=i)
    # the groups hold all a run needs: the walls would only be pickled back
    return work if job.keep_walls else dataclasses.replace(work, perims=[])


@dataclass(frozen=True)
class _Runs:
    """What every run of layers needs."""
    layers: Sequence[Layer]
    work: list
    regions: list
    profile: object
    skirt: Sequence[Road]
    seam_at: np.ndarray
    avoid: MultiPolygon | None


def _build_run(job: _Runs, run) -> list[LayerToolpaths]:
    """Layers a .. b-1, in order, from `start`."""
    a, b, pos = run
    seam_at, out = job.seam_at, []
    for i in range(a, b):
        lt, pos = build_layer(job.layers[i], job.work[i], job.profile, pos,
                              number=i, region=job.regions[i],
                              extra_first=job.skirt if i == 0 else (), seam_at=seam_at,
                              avoid=job.avoid)
        out.append(lt)
        # the next layer's seams go behind this one's longest outer wall's
        outer = [r for r in lt.roads if r.feature is Feature.WALL_OUTER]
        if outer:
            seam_at = max(outer, key=lambda r: r.length).start + (0.0, paths.SEAM_BEHIND)
    return out


def _region_perimeters(region: MultiPolygon, *, width: float, count: int) -> list[Perimeters]:
    """One layer's walls per island."""
    return [generate_perimeters(isl, width, count) for isl in polygons(region)]


def build_toolpaths(layers: Sequence[Layer], profile, *, avoid=None, memo=None) -> PrintPlan:
    """Every layer's toolpaths, raft first, in the part's frame (the raft
    below the first layer's bottom).

    ``avoid``: an XY area of the part frame (the QR code's square, see
    ``code_square``) where no wall has its seam if it can have it elsewhere.
    ``memo`` (a ``qr3d_slice.memo.Memo``): reuse the regions, walls and runs
    of layers whose inputs an earlier call had (a batch of codes on one
    part: see ``_RunKeys``); the plan is the one a call without it builds."""
    check_layers(layers)
    p = profile.process
    w = p.road_width_mm
    keys = None if memo is None else _RunKeys(layers, profile, avoid)
    regions = ([prepare_region(layer.region) for layer in layers] if keys is None
               else [memo.get_or("region", k, lambda layer=layer: prepare_region(layer.region))
                     for layer, k in zip(layers, keys.raw)])
    if all(r.is_empty for r in regions):
        raise QR3DError(None, "$", "nothing to print: every layer is empty")
    if keys is not None:
        keys.prepared(regions)

    first_region = next(r for r in regions if not r.is_empty)
    # the regions' bounds, not their union's (the same box to 1e-11 mm, in
    # no time: a union of every layer took a tenth of a second)
    x0, y0, x1, y1 = (float(v) for v in shapely.total_bounds(regions))
    pos = np.array([x0, y0])
    seam_at = paths.seam_target((x0, y0, x1, y1))
    if avoid is not None:
        avoid = as_multipolygon(avoid)
        avoid = None if avoid.is_empty else avoid
    z0 = layers[0].z_bottom

    def raft_and_skirt():
        out, at = [], pos
        for raft_layer in build_raft(first_region, profile, z0):
            roads, end = paths.order_roads(raft_layer.roads, at)
            moves = paths.with_travels(roads, raft_layer.footprint, at,
                                       retract_min=p.retract_min_travel_mm, z_hop=p.z_hop_mm)
            out.append(LayerToolpaths(raft_layer.number, raft_layer.z, raft_layer.height,
                                      tuple(moves), raft_layer.footprint))
            at = end
        return out, at, build_skirt(first_region, profile, layers[0].height)

    raft_key = None if keys is None else keys.raft(first_region, z0, pos)
    out, start, skirt = (raft_and_skirt() if keys is None else
                         memo.get_or("raft", raft_key, raft_and_skirt))
    out = list(out)
    # Runs of RUN_LAYERS layers over the pool: within a run each layer starts
    # where the last ended and puts its seams behind the last's; a run starts
    # as the part does (seams at the rear).  Fixed runs, not one per core, so
    # the G-code is the same on every machine.
    runs = [(a, min(a + RUN_LAYERS, len(layers)), start if a == 0 else seam_at)
            for a in range(0, len(layers), RUN_LAYERS)]
    run_keys = [None] * len(runs) if keys is None else [keys.run(r, seam_at, raft_key) for r in runs]
    built = [None] * len(runs) if keys is None else [memo.get("run", k) for k in run_keys]
    todo = [i for i, b in enumerate(built) if b is None or b is MISSING]
    need = sorted({i for t in todo for i in range(runs[t][0], runs[t][1])})

    # Each layer's walls, skin split and road groups over the pool, the
    # layers of the costliest runs first (QR grooves: many vertices), each
    # run built here, in order, as soon as its layers are in, while the pool
    # plans the rest.  The work is pure: its order changes nothing.
    known: list = [None] * len(layers)
    if keys is not None:
        for i in need:
            hit = memo.get("walls", keys.prep[i])
            known[i] = None if hit is MISSING else hit
    want = need       # every layer of the runs to build
    size = [shapely.get_num_coordinates(r) for r in regions]
    run_of = {i: t for t in todo for i in range(*runs[t][:2])}
    run_size = {t: sum(size[runs[t][0]:runs[t][1]]) for t in todo}
    order = sorted(range(len(want)), key=lambda k: (-run_size[run_of[want[k]]], -size[want[k]]))
    plans = _Plans(regions, [shapely.to_wkb(r) for r in regions], {}, known, profile,
                   keep_walls=keys is not None)
    work: list = [None] * len(layers)
    left = {t: runs[t][1] - runs[t][0] for t in todo}
    job = _Runs(layers, work, regions, profile, skirt, seam_at, avoid)
    for k, wk in as_done(_plan_one, want, shared=plans, order=order):
        i = want[k]
        work[i] = wk
        if keys is not None and known[i] is None:
            memo.put("walls", keys.prep[i], wk.perims)
        t = run_of[i]
        left[t] -= 1
        if left[t] == 0:
            run = _build_run(job, runs[t])
            built[t] = run if keys is None else memo.put("run", run_keys[t], run)
            for j in range(*runs[t][:2]):
                work[j] = None            # built: its points are in the run now
    for run in built:
        out.extend(run)
    zmax = max(layer.z for layer in layers)
    return PrintPlan(layers=tuple(out), part_bounds=(x0, y0, z0, x1, y1, zmax),
                     raft_height=raft_height(profile))


class _RunKeys:
    """Digests of everything a run of layers is built from: its layers'
    numbers, heights and prepared regions, and those of the skin's reach
    around it (``top_layers`` above, ``bottom_layers`` below: the solid
    areas look there), the place it starts, the seams' target, the area the
    seams avoid, the profile; the first run also the skirt's region."""

    def __init__(self, layers: Sequence[Layer], profile, avoid):
        self.layers = layers
        self.base = digest(repr(profile), None if avoid is None else shapely.to_wkb(avoid))
        self.raw = [digest(self.base, shapely.to_wkb(layer.region)) for layer in layers]
        self.reach = (profile.process.bottom_layers, profile.process.top_layers)
        self.prep: list[bytes] = []

    def prepared(self, regions) -> None:
        self.prep = [digest(self.base, shapely.to_wkb(r)) for r in regions]

    def raft(self, first_region, z0: float, pos) -> bytes:
        return digest(self.base, shapely.to_wkb(first_region), z0, pos, self.layers[0].height)

    def run(self, run, seam_at, raft_key: bytes) -> bytes:
        a, b, at = run
        below, above = self.reach
        window = [self.prep[i] if 0 <= i < len(self.prep) else None
                  for i in range(a - below, b + above)]
        zs = np.array([(lt.z, lt.height) for lt in self.layers[a:b]])
        return digest(self.base, a, b, np.asarray(at, dtype=float), seam_at, zs, window,
                      raft_key if a == 0 else None)     # run 0 starts after the raft, with the skirt


def code_square(part):
    """The XY square (part frame) of a part's embedded QR code, from the
    frame its embedding recorded (``qr.embedded``), or None."""
    from shapely.geometry import Polygon
    emb = getattr(getattr(part, "qr", None), "embedded", None)
    if emb is None or None in (emb.frame_origin, emb.frame_x, emb.frame_y):
        return None
    n, lm = emb.modules, emb.module_mm
    if not n or not lm:
        return None
    o, ex, ey = (np.asarray(v, dtype=float)[:3] for v in (emb.frame_origin, emb.frame_x, emb.frame_y))
    ex, ey = ex / np.linalg.norm(ex), ey / np.linalg.norm(ey)
    h = n * lm / 2
    corners = [o + sx * h * ex + sy * h * ey for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    square = Polygon([c[:2] for c in corners])
    # a code on a steep face (a cylinder's side) projects to a thin strip:
    # widen it by a module so the seams keep off the code's columns
    return square if square.area >= (n * lm) ** 2 / 4 else square.buffer(lm)
