"""The trapezoid / junction-deviation time estimate."""

import numpy as np
import pytest

from qr3d_slice.gcode_estimate import move_times, trapezoid_time

A = 2000.0
VMAX = (300.0, 300.0, 25.0, 45.0)


def times(points, feeds):
    pts = np.asarray(points, dtype=float)
    if pts.shape[1] == 2:
        pts = np.hstack([pts, np.zeros((len(pts), 2))])
    return move_times(pts, np.asarray(feeds, dtype=float), acceleration=A, max_feedrates=VMAX)


def test_single_move_trapezoid():
    t = times([[0, 0], [100, 0]], [50.0])
    assert t[0] == pytest.approx(2 * 50 / A + (100 - 50 ** 2 / A) / 50)


def test_short_move_never_reaches_cruise():
    L = 0.5
    t = times([[0, 0], [L, 0]], [100.0])
    assert t[0] == pytest.approx(2 * np.sqrt(L / A))


def test_straight_chain_is_one_move():
    one = times([[0, 0], [90, 0]], [60.0]).sum()
    many = times([[x, 0] for x in np.linspace(0, 90, 91)], [60.0] * 90).sum()
    assert many == pytest.approx(one, rel=1e-9)


def test_corners_cost_time_and_reversals_stop():
    straight = times([[0, 0], [10, 0], [20, 0]], [100.0, 100.0]).sum()
    corner = times([[0, 0], [10, 0], [10, 10]], [100.0, 100.0]).sum()
    back = times([[0, 0], [10, 0], [0, 0]], [100.0, 100.0]).sum()
    assert straight < corner < back
    assert back == pytest.approx(2 * times([[0, 0], [10, 0]], [100.0])[0])


def test_axis_feedrate_caps():
    t = times(np.array([[0, 0, 0, 0], [0, 0, 10, 0]]), [100.0])         # Z at most 25 mm/s
    assert t[0] == pytest.approx(10 / 25 + 25 / A)
    t = times(np.array([[0, 0, 0, 0], [0, 0, 0, -0.8]]), [36.0])        # E-only retraction
    assert t[0] == pytest.approx(2 * 36 / A + (0.8 - 36 ** 2 / A) / 36)


def test_trapezoid_time_vectorised():
    t = trapezoid_time(np.array([0.0, 1.0, 100.0]), 0.0, 0.0, 50.0, A)
    assert t[0] == 0 and t[1] > 0 and t[2] > 100 / 50
