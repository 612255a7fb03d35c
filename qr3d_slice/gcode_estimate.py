"""Print-time estimate: Marlin's motion planner, vectorised.

Each move is a trapezoid (accelerate, cruise, decelerate) at the profile's
acceleration.  Its cruise speed is the commanded feedrate capped so no axis
exceeds its maximum feedrate.  Speeds at the junctions between moves follow
Marlin 2's junction deviation rule (``JUNCTION_DEVIATION_MM``), capped by
both moves' cruise speeds; the printer starts and ends at rest, and at every
E-only move (retraction) or direction reversal it stops.

The planner's backward and forward passes are recurrences
``v_k^2 <= v_{k+1}^2 + 2 a L_k``; unrolled they are running minima,
``v_k^2 = min_m (c_m^2 + 2 a |S_k - S_m|)`` over the junction caps c_m and
the cumulative path length S -- one ``np.minimum.accumulate`` each way.
"""

from __future__ import annotations

import numpy as np

JUNCTION_DEVIATION_MM = 0.013   # Marlin 2 default


def move_times(positions: np.ndarray, feeds: np.ndarray, *, acceleration: float,
               max_feedrates, junction_deviation: float = JUNCTION_DEVIATION_MM) -> np.ndarray:
    """Seconds of each move.

    positions: (N + 1, 4) X Y Z E, the start and every move's target.
    feeds:     (N,) commanded feedrate of each move, mm/s.
    max_feedrates: (vx, vy, vz, ve) mm/s.
    """
    pos = np.asarray(positions, dtype=float)
    feeds = np.asarray(feeds, dtype=float)
    n = len(feeds)
    if n == 0:
        return np.zeros(0)
    d = np.diff(pos, axis=0)                        # (N, 4)
    lxyz = np.linalg.norm(d[:, :3], axis=1)
    travel = lxyz > 1e-9
    length = np.where(travel, lxyz, np.abs(d[:, 3]))
    vmax = np.asarray(max_feedrates, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        # speed along the move at which each axis hits its maximum
        axis_cap = np.where(np.abs(d) > 1e-12, vmax * length[:, None] / np.abs(d), np.inf)
    v = np.maximum(np.minimum(feeds, axis_cap.min(axis=1)), 1e-6)
    a = float(acceleration)

    # junction caps c[k] between move k-1 and move k (c[0] = c[N] = 0)
    c2 = np.zeros(n + 1)
    if n > 1:
        with np.errstate(divide="ignore", invalid="ignore"):
            unit = d[:, :3] / np.where(travel, lxyz, 1.0)[:, None]
        cos_t = -np.einsum("ij,ij->i", unit[:-1], unit[1:])   # Marlin's junction_cos_theta
        cos_t = np.clip(cos_t, -1.0, 1.0)
        sin_half = np.sqrt(np.maximum(0.5 * (1.0 - cos_t), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            vj2 = np.where(sin_half < 0.999999,
                           a * junction_deviation * sin_half / (1.0 - sin_half), np.inf)
        vj2 = np.where(cos_t > 0.999999, 0.0, vj2)            # reversal: stop
        vj2 = np.minimum(vj2, np.minimum(v[:-1], v[1:]) ** 2)
        vj2 = np.where(travel[:-1] & travel[1:], vj2, 0.0)     # E-only moves stop
        c2[1:-1] = vj2
    s = np.concatenate([[0.0], np.cumsum(length)])
    fwd = 2 * a * s + np.minimum.accumulate(c2 - 2 * a * s)
    bwd = np.minimum.accumulate((c2 + 2 * a * s)[::-1])[::-1] - 2 * a * s
    v2 = np.maximum(np.minimum(fwd, bwd), 0.0)    # both include the caps themselves
    v0, v1 = np.sqrt(v2[:-1]), np.sqrt(v2[1:])
    return trapezoid_time(length, v0, v1, v, a)


def trapezoid_time(length, v0, v1, v, a) -> np.ndarray:
    """Time of moves of ``length`` entered at v0, left at v1, cruising at
    most at v with acceleration a (all arrays or scalars, v0, v1 <= v)."""
    length = np.asarray(length, dtype=float)
    v0 = np.minimum(v0, v)
    v1 = np.minimum(v1, v)
    d_acc = (v * v - v0 * v0) / (2 * a)
    d_dec = (v * v - v1 * v1) / (2 * a)
    cruise = length - d_acc - d_dec
    t_full = (v - v0) / a + (v - v1) / a + np.maximum(cruise, 0.0) / v
    vp = np.sqrt(np.maximum((2 * a * length + v0 * v0 + v1 * v1) / 2, 0.0))
    vp = np.maximum(vp, np.maximum(v0, v1))
    t_peak = (vp - v0) / a + (vp - v1) / a
    return np.where(length <= 0, 0.0, np.where(cruise >= 0, t_full, t_peak))
