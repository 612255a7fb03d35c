"""Fixtures for the toolpath / G-code tests; puts this folder on sys.path
so tests can ``from gcode_parser import parse_gcode`` and ``import parts``."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from qr3d_slice.profile import load_profile, replace_settings  # noqa: E402

PROFILE_NAME = "zortrax-m200-abs"


@pytest.fixture(scope="session")
def profile():
    return load_profile(PROFILE_NAME)


@pytest.fixture(scope="session")
def profile_no_raft(profile):
    return replace_settings(profile, process={"raft": False})
