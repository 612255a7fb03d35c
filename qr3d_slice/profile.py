"""Printer / material / process profiles (TOML).

A profile is a TOML file with ``name``, ``description`` and three tables,
``[printer]``, ``[material]`` and ``[process]``.  Every key is required and
typed; the dataclasses below list them, and their field names are exactly
the TOML keys (``profile.process.layer_height_mm``).

Bundled profiles are package data (``qr3d_slice.profiles``, the top-level
``profiles/`` folder in the source tree) and are read through
``importlib.resources`` so they work from an installed wheel too.

Settings are applied in this order, each layer checked on its own for
unknown keys and types, the result checked for ranges:

1. the profile file,
2. the part's ``overrides`` object (``{"process": {"layer_height_mm": 0.19}}``),
3. command-line ``--set section.key=value`` strings (value in TOML syntax).

A range error names the key whose final value is wrong and the place that
value came from (the profile file, ``overrides.process.x`` in the part file,
or ``--set``).

The printer's hardware limits (``HARDWARE_LIMITS``: heater maxima, build
volume, feedrate and acceleration maxima) are the profile file's word on the
machine: layers 2 and 3 may lower them, never raise them above the file's
values.  A user with another printer uses another profile file.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Mapping

from .errors import QR3DError

BUNDLED_PACKAGE = "qr3d_slice.profiles"
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


@dataclass(frozen=True)
class PrinterSettings:
    model: str
    bed_x_mm: float
    bed_y_mm: float
    height_mm: float
    nozzle_mm: float
    filament_mm: float
    resolution_mm: float
    max_nozzle_c: int
    max_bed_c: int
    acceleration_mm_s2: float
    max_feedrate_x_mm_s: float
    max_feedrate_y_mm_s: float
    max_feedrate_z_mm_s: float
    max_feedrate_e_mm_s: float
    baud: int
    progress_m73: bool
    start_gcode: str
    end_gcode: str


@dataclass(frozen=True)
class MaterialSettings:
    name: str
    nozzle_c: int
    bed_c: int
    min_extrude_c: int
    fan_percent: int
    retract_mm: float
    retract_speed_mm_s: float
    density_g_cm3: float
    flow: float
    min_layer_time_s: float
    min_print_speed_mm_s: float


@dataclass(frozen=True)
class ProcessSettings:
    layer_height_mm: float
    layer_heights_offered: tuple[float, ...]
    first_layer_height_mm: float
    road_width_mm: float
    perimeters: int
    top_layers: int
    bottom_layers: int
    infill_density: float
    infill_pattern: str
    infill_angle_deg: float
    print_speed_mm_s: float
    perimeter_speed_mm_s: float
    outer_perimeter_speed_mm_s: float
    infill_speed_mm_s: float
    first_layer_speed_mm_s: float
    travel_speed_mm_s: float
    z_hop_mm: float
    retract_min_travel_mm: float
    raft: bool
    raft_layers: int
    raft_margin_mm: float
    raft_gap_mm: float
    raft_layer_height_mm: float
    chord_tol_mm: float


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    printer: PrinterSettings
    material: MaterialSettings
    process: ProcessSettings
    origin: str = ""   # where it was read from, for messages and `profiles show`
    # "section.key" -> (file, JSON path or --set) where each setting's value came from,
    # for checks after loading that must name it (not part of what a profile is)
    origins: Mapping[str, tuple[str, str]] = field(default_factory=dict, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """Nested plain dict in the TOML layout (lists for tuples)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for sec in SECTIONS:
            obj = getattr(self, sec)
            out[sec] = {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v)
                        for f in fields(obj)}
        return out

    def to_toml(self) -> str:
        """The resolved profile as TOML text (loads back with tomllib)."""
        d = self.to_dict()
        lines = [f"name = {_toml_value(d['name'])}",
                 f"description = {_toml_value(d['description'])}"]
        for sec in SECTIONS:
            lines += ["", f"[{sec}]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in d[sec].items()]
        return "\n".join(lines) + "\n"


SECTIONS: dict[str, type] = {
    "printer": PrinterSettings,
    "material": MaterialSettings,
    "process": ProcessSettings,
}
TOP_KEYS = {"name": str, "description": str}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    s = str(v)
    if "\n" in s:
        # multi-line basic string; escape backslashes and triple quotes
        body = s.replace("\\", "\\\\").replace('"""', '\\"\\"\\"')
        return '"""\n' + body + '"""'   # readers drop the newline after the opening quotes
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


# ---------------------------------------------------------------- types

def _field_types(cls: type) -> dict[str, str]:
    # annotations are strings (from __future__ import annotations)
    return {f.name: f.type for f in fields(cls)}


def _coerce(value: Any, typ: str, where: tuple[str, str]) -> Any:
    """Check one value against its declared type; ints are fine for floats,
    booleans never stand for numbers, floats never for ints."""
    file, path = where

    def fail(what: str):
        raise QR3DError(file, path, f"must be {what}, not {_describe(value)}")

    if typ == "str":
        if not isinstance(value, str):
            fail("a string")
        return value
    if typ == "bool":
        if not isinstance(value, bool):
            fail("true or false")
        return value
    if typ == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            fail("an integer")
        return value
    if typ == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail("a number")
        value = float(value)
        if not math.isfinite(value):
            fail("a finite number")
        return value
    if typ == "tuple[float, ...]":
        if not isinstance(value, (list, tuple)):
            fail("a list of numbers")
        out = []
        for i, x in enumerate(value):
            out.append(_coerce(x, "float", (file, f"{path}[{i}]")))
        return tuple(out)
    raise AssertionError(f"unhandled field type {typ}")  # a bug in this module


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return repr(value)


# ---------------------------------------------------------------- layers

# A layer is a nested dict {section: {key: value}} plus top-level keys; each
# value is kept with its origin (file, path) so range errors can name it.
_Settings = dict[str, Any]          # "section.key" or "name" -> value
_Origins = dict[str, tuple[str, str]]


def _merge_layer(settings: _Settings, origins: _Origins, layer: Any,
                 file: str, prefix: str, *, allow_top: bool) -> None:
    """Check a nested layer for unknown keys and types, then merge it."""
    def p(*keys: str) -> str:
        return ".".join(([prefix] if prefix else []) + list(keys))

    if not isinstance(layer, dict):
        raise QR3DError(file, prefix or "$", f"must be an object/table, not {_describe(layer)}")
    for key, value in layer.items():
        if key in TOP_KEYS:
            if not allow_top:
                raise QR3DError(file, p(key), "the profile's name and description cannot be overridden")
            settings[key] = _coerce(value, "str", (file, p(key)))
            origins[key] = (file, p(key))
            continue
        if key not in SECTIONS:
            raise QR3DError(file, p(key), f"unknown profile section {key!r}"
                            f" (known: {', '.join(SECTIONS)})")
        if not isinstance(value, dict):
            raise QR3DError(file, p(key), f"must be a table of settings, not {_describe(value)}")
        types = _field_types(SECTIONS[key])
        for k, v in value.items():
            if k not in types:
                raise QR3DError(file, p(key, k), f"unknown {key} setting {k!r}"
                                + _suggest(k, types))
            settings[f"{key}.{k}"] = _coerce(v, types[k], (file, p(key, k)))
            origins[f"{key}.{k}"] = (file, p(key, k))


def _suggest(word: str, choices) -> str:
    import difflib
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _parse_set(text: str) -> tuple[str, str, Any]:
    """``section.key=value`` -> (section, key, value); value in TOML syntax,
    or the raw text for a string setting when it is not valid TOML."""
    file = "--set"
    if "=" not in text:
        raise QR3DError(file, text, "expected section.key=value")
    lhs, rhs = text.split("=", 1)
    lhs = lhs.strip()
    if lhs.count(".") != 1:
        raise QR3DError(file, lhs, "expected section.key=value, e.g. process.layer_height_mm=0.19")
    section, key = lhs.split(".")
    if section not in SECTIONS:
        raise QR3DError(file, lhs, f"unknown profile section {section!r} (known: {', '.join(SECTIONS)})")
    types = _field_types(SECTIONS[section])
    if key not in types:
        raise QR3DError(file, lhs, f"unknown {section} setting {key!r}" + _suggest(key, types))
    try:
        value = tomllib.loads("v = " + rhs.strip())["v"]
    except tomllib.TOMLDecodeError:
        if types[key] != "str":
            raise QR3DError(file, lhs, f"cannot read {rhs.strip()!r} as a TOML value") from None
        value = rhs.strip()   # --set material.name=PLA: a bare word means the string
    return section, key, value


# ---------------------------------------------------------------- hardware limits

# Settings that keep the machine from harm: the heaters' maxima, the build
# volume, and the feedrate and acceleration maxima of its firmware.  A part
# file's overrides or --set may lower them (a tighter limit is always safe),
# never raise them above the profile file's values.
HARDWARE_LIMITS: tuple[str, ...] = (
    "printer.max_nozzle_c", "printer.max_bed_c",
    "printer.bed_x_mm", "printer.bed_y_mm", "printer.height_mm",
    "printer.max_feedrate_x_mm_s", "printer.max_feedrate_y_mm_s",
    "printer.max_feedrate_z_mm_s", "printer.max_feedrate_e_mm_s",
    "printer.acceleration_mm_s2",
)


def _check_not_raised(settings: _Settings, origins: _Origins, file_values: dict[str, Any],
                      profile_origin: str) -> None:
    """QR3DError, named where it was set, for a hardware limit above the profile file's value."""
    for key in HARDWARE_LIMITS:
        value, allowed = settings[key], file_values[key]
        if value > allowed:
            file, path = origins[key]
            raise QR3DError(file, path, f"{_describe(value)} is above the profile's {_describe(allowed)}"
                            f" ({profile_origin}): overrides and --set may lower the printer's limits"
                            " but not raise them; a user with another printer uses another profile file")


# ---------------------------------------------------------------- ranges

# (key, predicate(value, settings), phrase) — phrase says what is required.
_G = Callable[[Any, dict], bool]


def _pos(v, s):
    return v > 0


def _nonneg(v, s):
    return v >= 0


_RANGES: list[tuple[str, _G, Callable[[dict], str]]] = []


def _rule(key: str, pred: _G, phrase: str | Callable[[dict], str]):
    _RANGES.append((key, pred, phrase if callable(phrase) else (lambda s, t=phrase: t)))


for _k in ("bed_x_mm", "bed_y_mm", "height_mm", "nozzle_mm", "filament_mm", "resolution_mm",
           "acceleration_mm_s2", "max_feedrate_x_mm_s", "max_feedrate_y_mm_s",
           "max_feedrate_z_mm_s", "max_feedrate_e_mm_s", "max_nozzle_c", "baud"):
    _rule(f"printer.{_k}", _pos, "must be > 0")
_rule("printer.max_bed_c", _nonneg, "must be >= 0")
_rule("printer.model", lambda v, s: v.strip() != "", "must not be empty")

_rule("material.name", lambda v, s: v.strip() != "", "must not be empty")
_rule("material.nozzle_c", lambda v, s: 0 <= v <= s["printer.max_nozzle_c"],
      lambda s: f"must be in 0..{s['printer.max_nozzle_c']} (printer.max_nozzle_c)")
_rule("material.nozzle_c", lambda v, s: v >= s["material.min_extrude_c"],
      lambda s: f"must be >= material.min_extrude_c ({s['material.min_extrude_c']}):"
                " the firmware refuses to extrude below it")
_rule("material.bed_c", lambda v, s: 0 <= v <= s["printer.max_bed_c"],
      lambda s: f"must be in 0..{s['printer.max_bed_c']} (printer.max_bed_c)")
_rule("material.min_extrude_c", lambda v, s: 0 <= v <= s["printer.max_nozzle_c"],
      lambda s: f"must be in 0..{s['printer.max_nozzle_c']} (printer.max_nozzle_c)")
_rule("material.fan_percent", lambda v, s: 0 <= v <= 100, "must be in 0..100")
_rule("material.retract_mm", lambda v, s: 0 <= v <= 20, "must be in [0, 20] mm")
_rule("material.retract_speed_mm_s", lambda v, s: 0 < v <= s["printer.max_feedrate_e_mm_s"],
      lambda s: f"must be in (0, {s['printer.max_feedrate_e_mm_s']}] (printer.max_feedrate_e_mm_s)")
_rule("material.density_g_cm3", lambda v, s: 0 < v <= 25, "must be in (0, 25] g/cm3")
_rule("material.flow", lambda v, s: 0 < v <= 2, "must be in (0, 2]")
_rule("material.min_layer_time_s", lambda v, s: 0 <= v <= 600, "must be in [0, 600] s (0: off)")


def _le_nozzle(v, s):
    return 0 < v <= s["printer.nozzle_mm"]


def _nozzle_phrase(s):
    return f"must be in (0, {s['printer.nozzle_mm']}] (printer.nozzle_mm)"


for _k in ("layer_height_mm", "first_layer_height_mm", "raft_layer_height_mm"):
    _rule(f"process.{_k}", _le_nozzle, _nozzle_phrase)
_rule("process.layer_heights_offered", lambda v, s: len(v) > 0, "must not be empty")
_rule("process.layer_heights_offered", lambda v, s: all(_le_nozzle(x, s) for x in v),
      lambda s: f"each must be in (0, {s['printer.nozzle_mm']}] (printer.nozzle_mm)")
_rule("process.road_width_mm", lambda v, s: 0 < v <= 3 * s["printer.nozzle_mm"],
      lambda s: f"must be in (0, {3 * s['printer.nozzle_mm']:g}] (3 x printer.nozzle_mm)")
for _k in ("perimeters", "top_layers", "bottom_layers"):
    _rule(f"process.{_k}", lambda v, s: 0 <= v <= 1000, "must be in 0..1000")
_rule("process.raft_layers", lambda v, s: 1 <= v <= 100, "must be in 1..100")
_rule("process.infill_density", lambda v, s: 0 < v <= 1, "must be in (0, 1]")
_rule("process.infill_pattern", lambda v, s: v in ("rectilinear", "grid"),
      "must be 'rectilinear' or 'grid'")


def _xy_speed_phrase(s):
    return (f"must be in (0, {min(s['printer.max_feedrate_x_mm_s'], s['printer.max_feedrate_y_mm_s'])}]"
            " (the printer's X/Y maximum feedrate)")


for _k in ("print_speed_mm_s", "perimeter_speed_mm_s", "outer_perimeter_speed_mm_s",
           "infill_speed_mm_s", "first_layer_speed_mm_s", "travel_speed_mm_s"):
    _rule(f"process.{_k}", lambda v, s: 0 < v <= min(s["printer.max_feedrate_x_mm_s"],
                                                     s["printer.max_feedrate_y_mm_s"]),
          _xy_speed_phrase)
_rule("material.min_print_speed_mm_s",
      lambda v, s: 0 < v <= min(s["printer.max_feedrate_x_mm_s"], s["printer.max_feedrate_y_mm_s"]),
      _xy_speed_phrase)
_rule("process.z_hop_mm", lambda v, s: 0 <= v <= 10, "must be in [0, 10] mm")
_rule("process.retract_min_travel_mm", _nonneg, "must be >= 0")
_rule("process.raft_margin_mm", lambda v, s: 0 <= v <= 50, "must be in [0, 50] mm")
_rule("process.raft_gap_mm", lambda v, s: 0 <= v <= s["printer.nozzle_mm"],
      lambda s: f"must be in [0, {s['printer.nozzle_mm']}] (printer.nozzle_mm)")
_rule("process.chord_tol_mm", lambda v, s: 0 < v <= 0.1, "must be in (0, 0.1] mm")


def _check_ranges(settings: _Settings, origins: _Origins) -> None:
    for key, pred, phrase in _RANGES:
        value = settings[key]
        if not pred(value, settings):
            file, path = origins[key]
            raise QR3DError(file, path, f"{phrase(settings)}, not {_describe(value)}")


# ---------------------------------------------------------------- loading

def list_profiles() -> list[str]:
    """Names of the bundled profiles, sorted."""
    root = importlib.resources.files(BUNDLED_PACKAGE)
    return sorted(p.name[:-5] for p in root.iterdir()
                  if p.name.endswith(".toml") and p.is_file())


def is_bundled_name(name: str) -> bool:
    """A name without '/' (or '\\') and not ending in .toml means a bundled profile."""
    return "/" not in name and "\\" not in name and not name.endswith(".toml")


def _read_profile_text(name_or_path: str, base_dir: Path | None) -> tuple[str, str]:
    """(text, origin) of the profile; origin names it in messages."""
    if is_bundled_name(name_or_path):
        known = list_profiles()
        if not _NAME_RE.fullmatch(name_or_path) or name_or_path not in known:
            raise QR3DError(None, None, f"no bundled profile {name_or_path!r}"
                            f" (bundled: {', '.join(known) or 'none'};"
                            " a profile file is named by a path ending in .toml)")
        res = importlib.resources.files(BUNDLED_PACKAGE) / f"{name_or_path}.toml"
        return res.read_text(encoding="utf-8"), f"{name_or_path}.toml (bundled)"
    path = Path(name_or_path)
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    try:
        size = path.stat().st_size
        if size > 1 << 20:  # a profile is a few kB; refuse nonsense before reading
            raise QR3DError(str(path), "$", f"profile file too large ({size} bytes, at most 1 MiB)")
        data = path.read_bytes()
    except OSError as e:
        raise QR3DError(str(path), None, f"cannot read profile: {e.strerror or e}") from None
    try:
        return data.decode("utf-8"), str(path)
    except UnicodeDecodeError as e:
        raise QR3DError(str(path), "$", f"not UTF-8 text (byte {e.start})") from None


def load_profile(name_or_path: str, *, base_dir: Path | None = None,
                 overrides: dict | None = None, sets: list[str] | None = None,
                 source: str = "") -> Profile:
    """Read, override and check a profile.

    name_or_path: a bundled name, or a path (relative to base_dir).
    overrides: the part file's ``overrides`` object; its errors are named
      ``overrides.section.key`` in file ``source`` (the part file).
    sets: ``--set section.key=value`` strings from the command line.
    """
    if not isinstance(name_or_path, str) or not name_or_path:
        raise QR3DError(source or None, "profile", "must be a profile name or a path")
    try:
        text, origin = _read_profile_text(name_or_path, base_dir)
    except QR3DError as e:
        # named by the part's `profile` field when there is a part file
        if source:
            raise QR3DError(source, "profile", (f"{e.file}: " if e.file else "") + e.message) from None
        raise
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise QR3DError(origin, "$", f"invalid TOML: {e}") from None

    settings: _Settings = {}
    origins: _Origins = {}
    _merge_layer(settings, origins, doc, origin, "", allow_top=True)
    missing = [k for k in TOP_KEYS if k not in settings]
    missing += [f"{sec}.{f.name}" for sec, cls in SECTIONS.items() for f in fields(cls)
                if f"{sec}.{f.name}" not in settings]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise QR3DError(origin, missing[0], f"required setting is missing{more}")

    file_values = {k: settings[k] for k in HARDWARE_LIMITS}
    if overrides is not None:
        _merge_layer(settings, origins, overrides, source or "part", "overrides", allow_top=False)
        _check_not_raised(settings, origins, file_values, origin)
    for text_set in sets or ():
        section, key, value = _parse_set(text_set)
        where = ("--set", f"{section}.{key}")
        settings[f"{section}.{key}"] = _coerce(value, _field_types(SECTIONS[section])[key], where)
        origins[f"{section}.{key}"] = where
        _check_not_raised(settings, origins, file_values, origin)

    _check_ranges(settings, origins)
    sections = {sec: cls(**{f.name: settings[f"{sec}.{f.name}"] for f in fields(cls)})
                for sec, cls in SECTIONS.items()}
    return Profile(name=settings["name"], description=settings["description"],
                   origin=origin, origins=origins, **sections)


def overrides_with_sets(overrides: dict, sets) -> dict:
    """A part file's `overrides` with --set strings applied on top, nested
    like the profile TOML (the settings a written part file records)."""
    out = {sec: dict(v) if isinstance(v, dict) else v for sec, v in overrides.items()}
    for text in sets or ():
        section, key, value = _parse_set(text)
        out.setdefault(section, {})[key] = value
    return out


def replace_settings(profile: Profile, **changes: dict[str, Any]) -> Profile:
    """A copy with some settings changed, unchecked (for tests / internal use):
    ``replace_settings(p, process={"raft": False})``."""
    new = {sec: dataclasses.replace(getattr(profile, sec), **chg) for sec, chg in changes.items()}
    return dataclasses.replace(profile, **new)
