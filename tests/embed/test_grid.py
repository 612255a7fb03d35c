"""Step 1: knot lines and offset points of the code grid."""

import numpy as np

from qr3d_slice.embed.grid import CodeGrid


def test_lines_follow_1_4_4_1_and_buffer():
    m = np.zeros((21, 21), bool)
    g = CodeGrid(m, 1.2)
    lines = g.lines
    assert len(lines) == 4 * 21 + 7
    assert np.allclose(lines, -lines[::-1])                  # symmetric about the centre
    steps = np.diff(lines)
    assert np.allclose(steps[:3], 0.01 * 21 * 1.2 / 3)      # l_b = 0.01 l over 3 intervals
    module = steps[3:3 + 4] / 1.2
    assert np.allclose(module, [0.1, 0.4, 0.4, 0.1])        # 1:4:4:1
    assert np.isclose(lines[3], -0.5 * 21 * 1.2)


def test_offset_points_of_an_isolated_and_of_adjacent_modules():
    m = np.zeros((21, 21), bool)
    m[5, 5] = True             # isolated
    m[10, 10] = m[10, 11] = True   # a pair side by side
    g = CodeGrid(m, 1.0)
    x, y = np.meshgrid(g.lines, g.lines, indexing="ij")
    off = g.offset_mask(x, y)
    row, col = g.module_index(x + 1e-9, y - 1e-9)
    # The isolated module: its 3 x 3 interior grid points only.
    iso = off & (row == 5) & (col == 5)
    assert iso.sum() == 9
    # The pair shares a knot line: 3 x 3 + 3 x 3 interior + 3 on the shared edge.
    pair = off & (row == 10) & ((col == 10) | (col == 11))
    assert pair.sum() == 9 + 9 + 3
    assert off.sum() == 9 + 21


def test_module_centres_read_as_on_paper():
    m = np.zeros((21, 21), bool)
    m[0, 0] = True  # top-left
    g = CodeGrid(m, 1.0)
    x, y = g.module_centres()
    assert x[0, 0] < 0 and y[0, 0] > 0       # row 0, column 0 lies at -x, +y
    assert g.dark_at(x, y)[0, 0] and g.dark_at(x, y).sum() == 1
