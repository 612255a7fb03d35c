"""Slicing options that are not profile settings, given as OctoPrint
overrides (``profile.<key>`` parameters of a slice request) next to the
profile's ``section.key`` settings:

``until_readable``   ``qr3d slice --until-readable`` (true/false);
``qr.data``, ``qr.at`` ("X,Y,Z" or "U,V"), ``qr.surface`` ("face:N"),
``qr.module_mm``, ``qr.ecc``, ``qr.rotate_deg``, ``qr.ob_lim``
                     the code of a bare STEP file, as ``--data``, ``--at``, ...

Each is checked here, so a bad one fails the slice with a clear message
instead of being dropped.
"""

from __future__ import annotations

import math
from typing import Any

from ..errors import QR3DError

QR_KEYS = ("data", "at", "surface", "module_mm", "ecc", "rotate_deg", "ob_lim")
OPTION_KEYS = ("until_readable", *(f"qr.{k}" for k in QR_KEYS))
ECC = ("L", "M", "Q", "H")


def split(overrides: dict | None) -> tuple[dict, dict]:
    """(slicing options, profile overrides) of OctoPrint's overrides."""
    opts, rest = {}, {}
    for key, value in (overrides or {}).items():
        if key == "qr" and isinstance(value, dict):        # nested {"qr": {"data": ...}}
            opts.update({f"qr.{k}": v for k, v in value.items()})
        elif key in OPTION_KEYS or key.startswith("qr."):
            opts[key] = value
        else:
            rest[key] = value
    return opts, rest


def check(opts: dict, *, file: str = "override") -> None:
    """QR3DError for the first unknown or ill-typed option."""
    until_readable(opts)
    step_qr(opts, file=file)


def until_readable(opts: dict) -> bool:
    v = opts.get("until_readable", False)
    if isinstance(v, str) and v.lower() in ("true", "false"):
        v = v.lower() == "true"
    if not isinstance(v, bool):
        raise QR3DError("override", "until_readable", f"must be true or false, not {v!r}")
    return v


def step_qr(opts: dict, *, file: str) -> dict | None:
    """The `qr` object of a bare STEP file the qr.* options give (None: none)."""
    given = {k[3:]: v for k, v in opts.items() if k.startswith("qr.")}
    if not given:
        return None
    for k in given:
        if k not in QR_KEYS:
            raise QR3DError("override", f"qr.{k}", f"unknown code option (known: "
                            f"{', '.join('qr.' + q for q in QR_KEYS)})")
    if "data" not in given:
        raise QR3DError(file, None, f"qr.{next(iter(given))} needs qr.data (the code's data)")
    if "at" not in given:
        raise QR3DError(file, None, "qr.data needs qr.at X,Y,Z (the code's centre)")
    qr: dict[str, Any] = {}
    if not isinstance(given["data"], str) or not given["data"]:
        raise QR3DError("override", "qr.data", "must be the code's data (text)")
    qr["data"] = given["data"]
    at = _numbers(given["at"])
    qr["at"] = {"point" if len(at) == 3 else "uv": at}
    if "surface" in given:
        if not isinstance(given["surface"], str):
            raise QR3DError("override", "qr.surface", "must be face:N")
        qr["surface"] = given["surface"]
    if "ecc" in given:
        if given["ecc"] not in ECC:
            raise QR3DError("override", "qr.ecc", f"must be one of {', '.join(ECC)}, "
                            f"not {given['ecc']!r}")
        qr["ecc"] = given["ecc"]
    for k, lo, hi in (("module_mm", 0.0, None), ("rotate_deg", -1e6, 1e6), ("ob_lim", 0.0, 1.0)):
        if k in given:
            qr[k] = _number(given[k], f"qr.{k}", lo, hi)
    return qr


def _numbers(v: Any) -> list[float]:
    items = v.split(",") if isinstance(v, str) else v
    try:
        nums = [float(x) for x in items]
    except (TypeError, ValueError):
        nums = []
    if len(nums) not in (2, 3) or not all(math.isfinite(x) and abs(x) < 1e5 for x in nums):
        raise QR3DError("override", "qr.at", f"must be X,Y,Z (mm) or U,V: finite numbers, not {v!r}")
    return nums


def _number(v: Any, key: str, lo: float, hi: float | None) -> float:
    try:
        x = float(v) if not isinstance(v, bool) else math.nan
    except (TypeError, ValueError):
        x = math.nan
    ok = math.isfinite(x) and x > lo and (hi is None or x < hi)
    if not ok:
        where = f"> {lo:g}" if hi is None else f"in ({lo:g}, {hi:g})"
        raise QR3DError("override", key, f"must be a number {where}, not {v!r}")
    return x
