"""build_toolpaths with a memo: the plan of a call without it, and only the
runs whose inputs changed are built again (a batch of codes on one part)."""

import pytest
from shapely.geometry import Point, box

from qr3d_slice.gcode import write_gcode
from qr3d_slice.memo import Memo
from qr3d_slice.slicer import toolpaths
from qr3d_slice.slicer.toolpaths import build_toolpaths
from support.synthetic_parts import stack

HEIGHT = 9.0      # 64 layers: three runs of 24


def plate(hole_at: float | None):
    """A 24 x 16 mm block; with a 3 mm hole through the layers around
    z = hole_at (a groove of one code), else solid."""
    def region(z):
        r = box(0, 0, 24, 16)
        if hole_at is not None and abs(z - hole_at) < 0.5:
            r = r.difference(Point(12, 8).buffer(1.5))
        return r
    return region


def gcode(profile, layers, memo=None):
    return write_gcode(build_toolpaths(layers, profile, memo=memo), profile, name="p").text


@pytest.fixture(scope="module")
def cases(profile):
    return {name: stack(profile, HEIGHT, plate(at)) for name, at in
            (("solid", None), ("low", 2.0), ("high", 8.0))}


def test_a_memo_changes_nothing(profile, cases):
    memo = Memo()
    for name in ("solid", "low", "high", "low"):
        assert gcode(profile, cases[name], memo) == gcode(profile, cases[name]), name


def test_only_the_runs_a_change_reaches_are_built_again(profile, cases):
    layers = cases["solid"]
    n_runs = -(-len(layers) // toolpaths.RUN_LAYERS)
    assert n_runs == 3
    memo = Memo()
    gcode(profile, layers, memo)
    assert memo.misses["run"] == 3 and memo.hits["run"] == 0
    gcode(profile, layers, memo)
    assert memo.hits["run"] == 3 and memo.hits["raft"] == 1
    # a hole at z = 8 (layers 55-61) changes the last run only; the skin
    # below it reaches 4 layers down, still inside that run
    walls_before = memo.misses["walls"]
    gcode(profile, cases["high"], memo)
    assert memo.misses["run"] == 4 and memo.hits["run"] == 5
    assert memo.misses["walls"] - walls_before == 7       # the holed layers' walls
    # a hole at z = 2 (layers 13-19): its skin reaches layers 9-23, all in run 0
    gcode(profile, cases["low"], memo)
    assert memo.misses["run"] == 5


def test_the_skin_reach_crosses_a_run_boundary(profile):
    """A hole in layers 24-27 (run 1) puts skin in layers 20-23 (run 0):
    both runs are built again, and the plan is a fresh one's."""
    layers = stack(profile, HEIGHT, plate(None))
    z = [lt.z - lt.height / 2 for lt in layers]
    holed = stack(profile, HEIGHT, lambda zz: box(0, 0, 24, 16).difference(
        Point(12, 8).buffer(1.5)) if z[24] - 1e-6 <= zz <= z[27] + 1e-6 else box(0, 0, 24, 16))
    memo = Memo()
    gcode(profile, layers, memo)
    assert gcode(profile, holed, memo) == gcode(profile, holed)
    assert memo.misses["run"] == 3 + 2
