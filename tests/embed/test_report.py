"""The run's report: Table 1's figures, and W per offset point on request."""

import numpy as np
import pytest

from qr3d_slice.embed.pipeline import embed
from qr3d_slice.embed.report import report_dict, table1
from support.embedding import load


@pytest.fixture(scope="module")
def puck():
    part = load("puck")
    return part, embed(part)


def test_points_carry_every_offset_points_w_and_depth(puck):
    part, emb = puck
    gr = emb.grooves
    rep = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name)
    assert rep["offset_points"] == len(rep["points"]) == len(gr.w)
    w = np.array([p["w"] for p in rep["points"]])
    assert np.abs(w - gr.w).max() <= 5e-5                     # rounded to 4 places
    assert (gr.w < part.qr.ob_lim).mean() * 100 == pytest.approx(rep["n_lim_percent"], abs=0.005)
    assert max(p["depth_mm"] for p in rep["points"]) == pytest.approx(rep["max_depth_mm"], abs=1e-3)


def test_without_points_the_figures_are_the_same(puck):
    part, emb = puck
    full = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name)
    short = report_dict(emb, part.qr.ob_lim, part.qr.local_offsets, part.name, points=False)
    assert "points" not in short
    assert short == {k: v for k, v in full.items() if k != "points"}
    assert table1(short) == table1(full)
    assert "puck" in table1(short).splitlines()[1]
