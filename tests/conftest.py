"""Fixtures shared across the test folders (helpers live in tests/lib/support)."""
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
    at the example's own settings, sliced once per session (the golden test
    and the acceptance tests read the same G-code)."""
    from qr3d_slice.cli import main

    made: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in made:
            out = tmp_path_factory.mktemp("examples") / f"{name}.gcode"
            assert main(["slice", str(EXAMPLES / f"{name}.json"), "-o", str(out)]) == 0
            made[name] = out
        return made[name]
    return get
