"""The small types passed between the toolpath stages.

    Layer           one slice of the part: z, height, cross-section region
    Feature         what a road is (the ``;TYPE:`` comment it gets)
    Road            one extruded polyline: width x height, one feature, one speed
    Travel          a non-extruding move between roads, with its retraction
    LayerToolpaths  a layer's roads and travels in print order
    PrintPlan       every layer (raft included) ready for the G-code writer

Coordinates are the part's own (as designed), its bottom normally at z = 0;
the raft (when there is one) is below the first layer, at negative z.  The
G-code writer places the whole stack on the bed by one translation
(``;PLACEMENT: dx dy dz``); nothing before it knows where the bed is.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon


@dataclass(frozen=True, eq=False)
class Layer:
    """One layer from the slicer."""

    index: int            # 0 = the part's first layer
    z: float              # top of the layer = nozzle height, part frame (bottom at 0)
    height: float         # layer thickness; z - height is the layer's bottom
    region: MultiPolygon  # the part's cross-section at mid-height

    @property
    def z_bottom(self) -> float:
        return self.z - self.height


class Feature(enum.Enum):
    """Kinds of road.  ``value`` is the Cura ``;TYPE:`` name viewers colour by."""

    WALL_OUTER = "WALL-OUTER"
    WALL_INNER = "WALL-INNER"
    GAP_FILL = "GAP-FILL"      # centreline roads in gaps too thin for walls
    SKIN = "SKIN"              # solid top / bottom infill
    FILL = "FILL"              # sparse infill
    SUPPORT = "SUPPORT"        # the raft
    SKIRT = "SKIRT"

    @property
    def gcode_type(self) -> str:
        """The ``;TYPE:`` written to G-code.  Cura has no gap-fill type; it
        prints those roads as part of the inner walls, and so do we."""
        return "WALL-INNER" if self is Feature.GAP_FILL else self.value


@dataclass(frozen=True, eq=False)
class Road:
    """An extruded polyline of one height and feature.

    ``points`` is (N, 2), N >= 2, in print order; a closed loop repeats its
    first point at the end.  ``speed`` is the print speed in mm/s.  The road
    is ``width`` wide, or -- gap fill, whose width follows the gap --
    ``widths[k]`` wide along segment k (then ``width`` is the largest).
    """

    points: np.ndarray
    width: float
    height: float
    feature: Feature
    speed: float
    closed: bool = False
    widths: np.ndarray | None = None   # (N - 1,) per-segment widths, or None

    @property
    def segment_widths(self) -> np.ndarray:
        """(N - 1,) width of each segment."""
        if self.widths is not None:
            return self.widths
        return np.full(len(self.points) - 1, float(self.width))

    @property
    def volume(self) -> float:
        """mm^3 of plastic the road lays down."""
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        return float((seg * self.segment_widths).sum() * self.height)

    def reversed(self) -> "Road":
        """The same road printed from its other end."""
        return dataclasses.replace(self, points=self.points[::-1].copy(),
                                   widths=None if self.widths is None else self.widths[::-1].copy())

    @property
    def start(self) -> np.ndarray:
        return self.points[0]

    @property
    def end(self) -> np.ndarray:
        return self.points[-1]

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


@dataclass(frozen=True, eq=False)
class Travel:
    """A move without extrusion from ``start`` to ``end`` (XY, same layer).

    ``retract``: pull the filament back before and push it after;
    ``hop``: lift Z by this much (mm) for the move (0 = no z-hop);
    ``via``: (K, 2) points passed on the way (a combed travel), or None.
    """

    start: np.ndarray
    end: np.ndarray
    retract: bool = False
    hop: float = 0.0
    via: np.ndarray | None = None

    @property
    def points(self) -> np.ndarray:
        """(K + 2, 2) the travel's path: start, via points, end."""
        parts = [np.asarray(self.start)[None, :2]]
        if self.via is not None and len(self.via):
            parts.append(np.asarray(self.via)[:, :2])
        parts.append(np.asarray(self.end)[None, :2])
        return np.concatenate(parts)

    @property
    def length(self) -> float:
        if self.via is None or not len(self.via):
            return float(np.hypot(*(np.asarray(self.end) - np.asarray(self.start))))
        return float(np.hypot(*np.diff(self.points, axis=0).T).sum())


@dataclass(frozen=True, eq=False)
class LayerToolpaths:
    """One printed layer: roads and travels alternate in print order.

    ``number`` is the Cura ``;LAYER:`` number: 0 for the part's first layer,
    negative for raft layers.  ``z`` is the nozzle height in the stack frame.
    """

    number: int
    z: float
    height: float
    moves: tuple[Road | Travel, ...]
    region: MultiPolygon = field(default_factory=MultiPolygon)  # what was printed over

    @property
    def roads(self) -> list[Road]:
        return [m for m in self.moves if isinstance(m, Road)]

    @property
    def travels(self) -> list[Travel]:
        return [m for m in self.moves if isinstance(m, Travel)]

    @property
    def is_raft(self) -> bool:
        return self.number < 0


@dataclass(frozen=True, eq=False)
class PrintPlan:
    """Everything the G-code writer needs, in the stack frame."""

    layers: tuple[LayerToolpaths, ...]
    part_bounds: tuple[float, float, float, float, float, float]  # part xmin ymin zmin xmax ymax zmax
    raft_height: float = 0.0   # raft top + air gap: the part's bottom in machine z

    @property
    def part_layers(self) -> list[LayerToolpaths]:
        return [lt for lt in self.layers if lt.number >= 0]


# ---------------------------------------------------------------- helpers

def as_multipolygon(geom, *, repair: bool = False) -> MultiPolygon:
    """Any areal shapely geometry (or None) as a MultiPolygon of its
    non-empty polygons; lines and points are dropped.  ``repair``: make an
    invalid geometry valid first (for input; shapely's own results are)."""
    if geom is None or geom.is_empty:
        return MultiPolygon()
    if repair and not geom.is_valid:
        geom = shapely.make_valid(geom)
    if isinstance(geom, MultiPolygon):
        return geom
    if isinstance(geom, Polygon):
        return MultiPolygon([geom])
    polys = [g for g in shapely.get_parts(geom) if isinstance(g, (Polygon, MultiPolygon))]
    flat: list[Polygon] = []
    for g in polys:
        flat.extend(g.geoms if isinstance(g, MultiPolygon) else [g])
    flat = [p for p in flat if not p.is_empty and p.area > 0]
    return MultiPolygon(flat) if flat else MultiPolygon()


def make_layers(planes, regions, z0: float = 0.0) -> list[Layer]:
    """Layers from ``planes.layer_planes`` (z_bottom, z_top) and the slicer's
    regions cut at each plane's mid-height; ``z0`` is the part's bottom when
    the planes were measured from 0 but the part is not there."""
    planes = list(planes)
    regions = list(regions)
    if len(planes) != len(regions):
        raise ValueError(f"{len(planes)} planes but {len(regions)} regions")
    return [Layer(i, z0 + top, top - bottom, as_multipolygon(r))
            for i, ((bottom, top), r) in enumerate(zip(planes, regions))]


def polygons(geom) -> list[Polygon]:
    """The polygons of an areal geometry, as a list."""
    return list(as_multipolygon(geom).geoms)


EMPTY = MultiPolygon()
