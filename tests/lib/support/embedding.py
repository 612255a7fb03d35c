"""Embedding helpers for the tests: the examples as parts (with qr fields
changed), and the depth of an embedding's grooves at the module centres."""

from __future__ import annotations

from qr3d_slice.partfile import part_from_dict
from qr3d_slice.projection import project_along

from .parts import EXAMPLES, example_doc


def load(name, **qr):
    doc = example_doc(name)
    doc["qr"].update(qr)
    return part_from_dict(doc, file=f"{name}.json", base_dir=EXAMPLES)


def module_depths(emb):
    """Depth of the embedded surface below the original at every module
    centre, measured along -k from the planar code grid."""
    x, y = emb.grid.module_centres()
    gamma = emb.frame.to_world(x.ravel(), y.ravel())
    k = emb.frame.k
    orig = project_along(emb.original, gamma, k)
    new = project_along(emb.grooves.middle, gamma, k)
    return (new.t - orig.t).reshape(x.shape)
