"""Fixtures shared across the test folders (helpers live in tests/lib/support)."""
import pytest

from support import sim


@pytest.fixture(scope="session")
def job3000():
    return sim.job3000()


@pytest.fixture(scope="session")
def job1500():
    return sim.job1500()
