"""Fixtures for the toolpath / G-code tests: the bundled profile, with and
without a raft."""

from __future__ import annotations

import pytest

from qr3d_slice.profile import load_profile, replace_settings

PROFILE_NAME = "zortrax-m200-abs"


@pytest.fixture(scope="session")
def profile():
    return load_profile(PROFILE_NAME)


@pytest.fixture(scope="session")
def profile_no_raft(profile):
    return replace_settings(profile, process={"raft": False})
