"""The part as typed objects: what every stage after the reader works on.

Surfaces (B-spline patches, composites of them), how they make a solid
(`Slab`, `Closed`, and the stage-neutral `SolidSpec`), the QR code
(`QRSpec`) and what an embedding did to it (`EmbeddedCode`), and the
`Part` that holds them with its resolved printer profile.  Nothing here
reads or writes JSON: that is `partfile`, at the edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence, Union

import numpy as np

from . import qrcode
from .bspline import BSplineSurface
from .profile import Profile
from .topology import edge_tolerance

if TYPE_CHECKING:
    from .topology import EdgeTopology


# ---------------------------------------------------------------- surfaces

@dataclass(frozen=True, eq=False)
class CompositeSurface:
    """B-spline patches that tile one surface, meeting edge to edge along
    knot lines (the paper's 5-patch split).  Each patch keeps its own
    parameters; together they span ``domain``."""

    patches: tuple[BSplineSurface, ...]

    @property
    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The box around all patch domains."""
        lo_u = min(float(p.knots_u[0]) for p in self.patches)
        hi_u = max(float(p.knots_u[-1]) for p in self.patches)
        lo_v = min(float(p.knots_v[0]) for p in self.patches)
        hi_v = max(float(p.knots_v[-1]) for p in self.patches)
        return (lo_u, hi_u), (lo_v, hi_v)

    @property
    def rational(self) -> bool:
        return any(p.weights is not None for p in self.patches)

    def patch_index(self, u: float, v: float) -> int | None:
        """The first patch whose parameter box holds (u, v), ends included."""
        for k, p in enumerate(self.patches):
            if p.knots_u[0] <= u <= p.knots_u[-1] and p.knots_v[0] <= v <= p.knots_v[-1]:
                return k
        return None


Surface = Union[BSplineSurface, CompositeSurface]


def surface_patches(s: Surface) -> tuple[BSplineSurface, ...]:
    """The B-spline patches of a surface (one for a plain B-spline)."""
    return s.patches if isinstance(s, CompositeSurface) else (s,)


# ---------------------------------------------------------------- the solid

@dataclass(frozen=True)
class Slab:
    """The volume between the plane z = base_z and one surface."""
    surface: str
    base_z: float
    kind: str = "slab"


@dataclass(frozen=True)
class Closed:
    """The volume bounded by all the part's surfaces."""
    kind: str = "closed"


@dataclass(frozen=True, eq=False)
class StepSolid:
    """The solid of a STEP file (the part file's `step`): an Open CASCADE
    B-rep (brep.BrepSolid).  The part's one surface is the code's face as an
    exact B-spline, named ``face:N``; the other faces stay in the B-rep.

    ``grooved`` is the face that carries an embedded code's grooves: the
    slicer cuts that face itself (brep.section_rings leaves it out), as
    Open CASCADE's plane intersector is slow and misses pieces on it."""

    file: str                      # `step` as written, or the file qr3d will write
    brep: Any                      # brep.BrepSolid
    face: int | None = None        # the code's face (face:N), None without a code
    grooved: int | None = None     # the face with the grooves, once embedded
    kind: str = "step"


def _as_patches(s) -> tuple[BSplineSurface, ...]:
    if isinstance(s, BSplineSurface):
        return (s,)
    if isinstance(s, CompositeSurface):
        return s.patches
    patches = tuple(s)
    if not patches or not all(isinstance(p, BSplineSurface) for p in patches):
        raise TypeError("a surface is a BSplineSurface, a CompositeSurface or a list of patches")
    return patches


@dataclass(frozen=True)
class Patch:
    """One B-spline patch of a solid, with the JSON path that names it."""

    surf: BSplineSurface
    surface: int        # index of its surface in the spec
    index: int          # index among that surface's patches
    label: str


@dataclass(frozen=True, eq=False)
class SolidSpec:
    """How surfaces make a solid, for the mesher and the slicer alike.

    kind "slab": surfaces holds exactly one surface (a tuple of the patches
    that tile it) and base_z is set.  kind "closed": all surfaces bound the
    solid.  labels name the surfaces in error messages (JSON paths such as
    ``surfaces.top``); file names the part file.
    """

    kind: str
    surfaces: tuple[tuple[BSplineSurface, ...], ...]
    labels: tuple[str, ...]
    base_z: float | None = None
    file: str | None = None
    composite: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in ("slab", "closed"):
            raise ValueError(f"kind must be 'slab' or 'closed', not {self.kind!r}")
        if self.kind == "slab" and (len(self.surfaces) != 1 or self.base_z is None):
            raise ValueError("a slab has exactly one surface and a base_z")
        if len(self.labels) != len(self.surfaces):
            raise ValueError("one label per surface")
        if not self.composite:
            object.__setattr__(self, "composite", tuple(len(s) > 1 for s in self.surfaces))

    @classmethod
    def slab(cls, surface, base_z: float, *, label: str = "surfaces.top",
             file: str | None = None) -> "SolidSpec":
        """surface: a BSplineSurface, a CompositeSurface or a list of patches."""
        comp = not isinstance(surface, BSplineSurface)
        return cls("slab", (_as_patches(surface),), (label,), float(base_z), file, (comp,))

    @classmethod
    def closed(cls, surfaces, *, labels: Sequence[str] | None = None,
               file: str | None = None) -> "SolidSpec":
        """surfaces: a list of surfaces, or a dict name -> surface."""
        if isinstance(surfaces, dict):
            labels = labels or [f"surfaces.{k}" for k in surfaces]
            surfaces = list(surfaces.values())
        surfaces = list(surfaces)
        labels = list(labels) if labels else [f"surfaces[{k}]" for k in range(len(surfaces))]
        comp = tuple(not isinstance(s, BSplineSurface) for s in surfaces)
        return cls("closed", tuple(_as_patches(s) for s in surfaces), tuple(labels), None, file, comp)

    @cached_property
    def patches(self) -> tuple[Patch, ...]:
        out = []
        for si, (patches, label) in enumerate(zip(self.surfaces, self.labels)):
            for k, p in enumerate(patches):
                lab = f"{label}.patches[{k}]" if self.composite[si] else label
                out.append(Patch(p, si, k, lab))
        return tuple(out)

    @cached_property
    def edge_tol(self) -> float:
        """The part format's edge tolerance (1e-6 x the control points' diagonal)."""
        return max(edge_tolerance(p.surf.control_points for p in self.patches), 1e-18)

    @cached_property
    def topology(self) -> "EdgeTopology":
        """Which patch edges meet which (computed once)."""
        from .topology import edge_topology
        return edge_topology(self.patches, self.edge_tol, file=self.file)


# ---------------------------------------------------------------- the code

@dataclass(frozen=True)
class QRAt:
    """Exactly one of uv / point is set."""
    uv: tuple[float, float] | None = None
    point: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class EmbeddedCode:
    """What an embedding did to the code (``qr.embedded`` in a part file).

    A part file's record is free-form: the fields qr3d writes are typed here
    and may be missing from a foreign record; other keys are kept in
    ``extra`` and written back unchanged.
    """

    by: str | None = None
    version: int | None = None
    modules: int | None = None
    module_mm: float | None = None
    code_patch: int | None = None          # the grooved patch of the composite surface
    # the 3D QR frame (origin, x, y, k; world, mm) as written: 3 numbers each
    frame_origin: Sequence[float] | None = None
    frame_x: Sequence[float] | None = None
    frame_y: Sequence[float] | None = None
    frame_k: Sequence[float] | None = None
    global_offsets: int | None = None
    local_offsets: int | None = None
    n_lim_percent: float | None = None
    n_lim_local_percent: float | None = None
    max_depth_mm: float | None = None
    d_max_mm: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class QRSpec:
    data: str
    surface: str
    at: QRAt
    ecc: str = "M"
    version: int | None = None          # as written: None = smallest that fits
    module_mm: float | None = None      # as written: None = alpha * printer.resolution_mm
    alpha: float = 3.0
    rotate_deg: float = 0.0
    ob_lim: float = 0.15
    max_offsets: int = 8
    local_offsets: int = 0
    embedded: EmbeddedCode | None = None   # set by an embedding (`qr3d embed`)
    symbol_version: int = 0             # the version actually used (resolved)
    # the code's centre in parameters: qr.at.uv, or qr.at.point projected onto
    # the surface (by part_checks); center_patch indexes a composite's patches
    center_uv: tuple[float, float] | None = None
    center_patch: int = 0

    @property
    def modules(self) -> int:
        """Modules per side, n (no quiet zone)."""
        return qrcode.modules(self.symbol_version)

    def module_size(self, profile: Profile) -> tuple[float, str]:
        """(l_m in mm, how it was chosen): qr.module_mm, else the paper's
        l_m = alpha x P_r with P_r the printer's resolution."""
        if self.module_mm is not None:
            return float(self.module_mm), "qr.module_mm"
        pr = profile.printer.resolution_mm
        return self.alpha * pr, f"alpha x P_r = {self.alpha:g} x {pr:g} mm (printer.resolution_mm)"

    def matrix(self) -> np.ndarray:
        return qrcode.qr_matrix(self.data, self.ecc, self.symbol_version)


# ---------------------------------------------------------------- the part

@dataclass(frozen=True, eq=False)
class Part:
    name: str
    units: str
    surfaces: dict[str, Surface]
    solid: Slab | Closed | StepSolid
    qr: QRSpec | None
    profile: Profile                      # resolved: profile file, overrides, then --set
    overrides: dict                       # the part file's `overrides`
    path: Path | None
    profile_ref: str = ""                 # the `profile` string as written
    sets: tuple[str, ...] = ()            # the --set strings applied to the profile
    warnings: tuple[str, ...] = field(default=())
    source: str | None = None             # the file's name in messages ('-': stdin)

    @property
    def module_mm(self) -> float | None:
        """l_m, or None without a code."""
        return None if self.qr is None else self.qr.module_size(self.profile)[0]

    @property
    def file(self) -> str | None:
        """The part file's name for messages ('-' for stdin)."""
        return self.source or (str(self.path) if self.path else None)

    @property
    def is_step(self) -> bool:
        return isinstance(self.solid, StepSolid)

    def solid_spec(self) -> SolidSpec:
        """The solid its surfaces make (a STEP part's solid is its B-rep:
        see StepSolid)."""
        if self.is_step:
            raise TypeError("a STEP part's solid is its B-rep, not a SolidSpec")
        if isinstance(self.solid, Slab):
            return SolidSpec.slab(self.surfaces[self.solid.surface], self.solid.base_z,
                                  label=f"surfaces.{self.solid.surface}", file=self.file)
        return SolidSpec.closed(dict(self.surfaces), file=self.file)
