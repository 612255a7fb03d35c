"""Part files for tests: the examples, and a small coded tag that embeds
and slices in seconds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


def example_doc(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def tag_doc(**qr) -> dict:
    """A 36 x 36 mm bicubic slab, 6 mm thick with a gentle dome, carrying a
    version-1 code ("SN-1") whose module size comes from the printer
    (module_mm null: l_m = alpha x printer.resolution_mm)."""
    n = 8
    knots = [0.0] * 4 + np.linspace(0, 1, n - 2)[1:-1].tolist() + [1.0] * 4
    xs = np.linspace(-18, 18, n)
    cp = [[[float(x), float(y), float(6.0 + 0.4 * np.cos(x / 12) * np.cos(y / 12))] for y in xs]
          for x in xs]
    doc = {"format": "qr3d-part/1", "name": "tag", "units": "mm",
           "surfaces": {"top": {"degree": [3, 3], "knots_u": knots, "knots_v": knots,
                                "control_points": cp}},
           "solid": {"kind": "slab", "surface": "top", "base_z": 0.0},
           "qr": {"data": "SN-1", "surface": "top", "at": {"uv": [0.5, 0.5]}, "ob_lim": 0.18,
                  "max_offsets": 6},
           "profile": "zortrax-m200-abs", "overrides": {}}
    doc["qr"].update(qr)
    return doc


def write_doc(doc: dict, path: Path) -> Path:
    path.write_text(json.dumps(doc))
    return path
