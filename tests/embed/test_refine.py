"""Step 4's refinement: the code's knots go into the middle patch exactly,
never past the degree where a code line falls on a knot the surface has."""

import numpy as np

from qr3d_slice.embed.refine import _insertable

CUBIC = np.array([0, 0, 0, 0, 0.5, 0.5, 0.5, 1, 1, 1, 1], float)


def test_a_code_line_on_a_knot_of_full_multiplicity_is_not_inserted():
    # a cubic conversion of a circle has triple knots (every 120 degrees); a code
    # line there (or within rounding of it) would make four: a torn surface
    got = _insertable(CUBIC, 3, np.array([0.75, 0.5 + 1e-16, 0.25, 0.5]))
    assert got.tolist() == [0.25, 0.75]


def test_a_code_line_on_a_lower_knot_raises_it_to_the_degree_and_no_further():
    knots = np.array([0, 0, 0, 0, 0.5, 1, 1, 1, 1], float)
    got = _insertable(knots, 3, np.array([0.5 - 1e-16, 0.5, 0.5, 0.3]))
    assert got.tolist() == [0.3, 0.5, 0.5]          # snapped onto 0.5, two more at most
    assert np.unique(np.concatenate([knots, got]), return_counts=True)[1].max() == 4
