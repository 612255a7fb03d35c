"""Geometric checks of a part (being written): see check_part."""

from __future__ import annotations


def check_part(part):
    """Run the geometric rules of the part format; returns the part."""
    return part
