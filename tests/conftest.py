"""Fixtures shared across the test folders (helpers live in tests/lib/support)."""
import fcntl
import os
from pathlib import Path

import pytest

from support import sim

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="session")
def job3000():
    return sim.job3000()


@pytest.fixture(scope="session")
def job1500():
    return sim.job1500()


@pytest.fixture(scope="session")
def example_gcode(tmp_path_factory):
    """``example_gcode("wave")``: the file `qr3d slice examples/wave.json` writes,
    at the example's own settings, sliced once per run (the golden test and the
    acceptance tests read the same G-code).  pytest-xdist's workers share it: the
    first to ask slices, under a lock, and the others read its file."""
    from qr3d_slice.cli import main

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent              # this run's, shared by its workers
    shared = root / "examples"
    shared.mkdir(exist_ok=True)

    def get(name: str) -> Path:
        out = shared / f"{name}.gcode"
        with open(shared / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not out.exists():        # `slice` renames a finished file into place
                assert main(["slice", str(EXAMPLES / f"{name}.json"), "-o", str(out)]) == 0
        return out
    return get


def pytest_collection_modifyitems(items):
    """pytest-xdist groups (--dist loadgroup): a module's tests run on one worker, so
    its module fixtures (an OctoPrint server, a batch's slices) are made once; and the
    modules that read the examples' G-code share a worker, which slices each example
    once, in turn, instead of one worker waiting on the other's lock."""
    examples = {item.module for item in items if "example_gcode" in item.fixturenames}
    for item in items:
        group = "examples" if item.module in examples else item.module.__name__
        item.add_marker(pytest.mark.xdist_group(group))
