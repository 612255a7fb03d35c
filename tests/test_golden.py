"""Golden G-code: `qr3d slice` of the three examples gives the G-code it gave
before the house was rebuilt (tests/golden/*.json, summed up by
support.gcode_summary from the output of 75aa766, the tablet at its new
Ob_lim 0.18), regenerated for issue 16: merged near-collinear points (5 um),
G92 E0 at every layer, aligned seams kept off the code square, combed travels;
and for issue 13: M73 progress at every layer, and layers under the minimum layer
time slowed (the same roads, their feeds lower); then with BLAS on one thread
(a few coordinates moved in the last printed digit).  A change that means
to change the G-code regenerates them and says why in its commit."""

import json
from pathlib import Path

import pytest

from support.gcode_summary import differences, summary

HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("name", ["wave", "puck", "tablet"])
def test_example_gcode_is_the_golden_one(name, example_gcode):
    out = example_gcode(name)
    want = json.loads((HERE / "golden" / f"{name}.json").read_text())
    got = summary(out.read_text())
    assert not differences(got, want), "\n".join(differences(got, want)[:20])
