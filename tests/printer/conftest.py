"""Fixtures for the printer tests (helpers live in support/sim.py)."""
import pytest

from printer.sample import synthetic_job


@pytest.fixture(scope="session")
def job3000():
    return synthetic_job(moves=3000, layers=15, seed=7)


@pytest.fixture(scope="session")
def job1500():
    return synthetic_job(moves=1500, layers=10, seed=11)
