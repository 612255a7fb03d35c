"""qr3d's TOML profiles as OctoPrint slicing profiles (no OctoPrint import).

OctoPrint keeps a slicer's profiles as files in its own folder
(``<basedir>/slicingProfiles/qr3d/<name>.profile``) and hands the slicer a
path.  A qr3d profile there is YAML holding the TOML profile key for key:

``name``, ``description``
    the qr3d profile's own top keys;
``printer``, ``material``, ``process``
    its three tables, every key, exactly as in the TOML file;
``sets``
    ``--set``-style strings (``process.layer_height_mm=0.19``) applied on
    top in order: OctoPrint's overrides (``profile.section.key`` parameters
    of a slice request, a PATCH of the profile) end up here.

A profile file can also be given as ``{"toml": "<the TOML text>"}`` (an
import): it is read and stored in the layout above.

`check` and `toml_file` hand the tables back to qr3d_slice.profile as a TOML
file, so every rule of the command line holds here too: unknown keys (with
a suggestion), types, ranges, and that a ``--set`` may lower the printer's
hardware limits but never raise them (another printer is another profile).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from ..errors import QR3DError
from ..profile import SECTIONS, list_profiles, load_profile

LAYOUT_KEYS = ("name", "description", *SECTIONS, "sets")


def bundled() -> dict[str, dict]:
    """name -> profile data of every profile qr3d ships."""
    return {name: with_sets(load_profile(name).to_dict(), []) for name in list_profiles()}


def with_sets(doc: dict, sets: list[str]) -> dict:
    out = dict(doc)
    out["sets"] = list(sets)
    return out


def normalize(data: Any, *, label: str) -> dict:
    """The stored layout of profile data as OctoPrint hands it over (an
    import ``{"toml": text}`` is read); QR3DError for anything else."""
    if not isinstance(data, dict):
        raise QR3DError(label, "$", f"profile data must be an object, not {type(data).__name__}")
    if set(data) == {"toml"}:
        return from_toml_text(data["toml"], label=label)
    unknown = [k for k in data if k not in LAYOUT_KEYS]
    if unknown:
        raise QR3DError(label, unknown[0], f"unknown key (known: {', '.join(LAYOUT_KEYS)}; "
                        "or {\"toml\": text} to import a profile file)")
    sets = data.get("sets", [])
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise QR3DError(label, "sets", "must be a list of section.key=value strings")
    return {k: data[k] for k in LAYOUT_KEYS if k in data} | {"sets": list(sets)}


def from_toml_text(text: Any, *, label: str) -> dict:
    """Profile data from the text of a qr3d TOML profile file (checked)."""
    if not isinstance(text, str):
        raise QR3DError(label, "toml", "must be the text of a TOML profile file")
    with _scratch(label) as path:
        path.write_text(text, encoding="utf-8")
        profile = _load(path, [], label)
    return with_sets(profile.to_dict(), [])


def sets_from_overrides(overrides: dict | None, *, label: str = "override") -> list[str]:
    """OctoPrint's overrides as ``--set`` strings: ``{"process.layer_height_mm":
    0.19}`` or nested ``{"process": {"layer_height_mm": 0.19}}``.  A string
    value passes as typed on a command line (TOML, or a bare word for a
    string setting); other JSON values are written as TOML."""
    out = []
    for key, value in (overrides or {}).items():
        if isinstance(value, dict):
            for k, v in value.items():
                out.append(f"{key}.{k}={_set_value(v, f'{key}.{k}', label)}")
        else:
            out.append(f"{key}={_set_value(value, key, label)}")
    return out


def _set_value(value: Any, key: str, label: str) -> str:
    if isinstance(value, str):
        return value
    try:
        return toml_value(value)
    except ValueError as e:
        raise QR3DError(label, key, str(e)) from None


def toml_value(v: Any) -> str:
    """A JSON/YAML value as TOML (a JSON string literal is a TOML basic string)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise ValueError(f"has no value ({type(v).__name__})" if v is None
                     else f"cannot be written as a TOML value ({type(v).__name__})")


def toml_text(data: dict, *, label: str) -> str:
    """The profile's name, description and tables as a TOML profile file;
    load_profile checks what it says."""
    lines = []
    try:
        for key in ("name", "description"):
            if key in data:
                lines.append(f"{key} = {toml_value(data[key])}")
        for sec in SECTIONS:
            table = data.get(sec)
            if table is None:
                continue
            if not isinstance(table, dict):
                lines.append(f"{sec} = {toml_value(table)}")   # load_profile names it
                continue
            lines += ["", f"[{sec}]"]
            for k, v in table.items():
                path = f"{sec}.{k}"
                lines.append(f"{json.dumps(str(k))} = {toml_value(v)}")
    except ValueError as e:
        raise QR3DError(label, locals().get("path", "$"), str(e)) from None
    return "\n".join(lines) + "\n"


@contextmanager
def toml_file(data: dict, *, label: str) -> Iterator[Path]:
    """A temporary TOML profile file with the data's tables (not its sets)."""
    with _scratch(label) as path:
        path.write_text(toml_text(data, label=label), encoding="utf-8")
        yield path


def check(data: dict, *, label: str):
    """The qr3d Profile the data stands for, its sets applied; QR3DError
    (named by label) when qr3d would refuse it."""
    with toml_file(data, label=label) as path:
        return _load(path, data.get("sets", []), label)


def _load(path: Path, sets: list[str], label: str):
    try:
        return load_profile(str(path), sets=sets)
    except QR3DError as e:
        raise relabel(e, path, label) from None


def relabel(e: QR3DError, path: Path | str, label: str) -> QR3DError:
    """The error with the scratch file's name replaced by the profile's label."""
    text = str(path)
    return QR3DError(label if e.file == text else (e.file or "").replace(text, label) or None,
                     e.path, e.message.replace(text, label))


@contextmanager
def _scratch(label: str) -> Iterator[Path]:
    folder = tempfile.mkdtemp(prefix="qr3d-octoprint-")
    path = Path(folder) / "profile.toml"
    try:
        yield path
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass
        os.rmdir(folder)
