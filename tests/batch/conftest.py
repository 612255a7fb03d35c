"""A part that embeds, slices and checks in a few seconds: the command tests'
tag made smaller (30 mm, 1 mm modules), sliced coarsely."""

import json

import pytest
from support.batch_parts import set_args, small_doc


@pytest.fixture
def part(tmp_path):
    p = tmp_path / "part.json"
    p.write_text(json.dumps(small_doc()))
    return p


@pytest.fixture
def fast():
    """--set arguments for the coarse slicing."""
    return set_args()
