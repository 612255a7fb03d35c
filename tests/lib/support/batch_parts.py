"""The batch tests' part: the command tests' tag made smaller (30 mm, 1 mm
modules), sliced coarsely (tests/batch)."""

import numpy as np

from .parts import tag_doc

# coarse slicing: what the tests look at (one code per file, decoded from its
# own roads) does not need the profile's finer settings
FAST = ["process.layer_height_mm=0.29", "process.raft=false", "process.infill_density=0.1",
        "process.perimeters=1", "process.top_layers=2", "process.bottom_layers=2"]


def small_doc(**qr) -> dict:
    doc = tag_doc(module_mm=1.0, **qr)
    xs = np.linspace(-15, 15, 8)
    doc["surfaces"]["top"]["control_points"] = [
        [[float(x), float(y), float(4.5 + 0.3 * np.cos(x / 10) * np.cos(y / 10))] for y in xs]
        for x in xs]
    return doc


def set_args(sets=FAST) -> list[str]:
    return [a for s in sets for a in ("--set", s)]
