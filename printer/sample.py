"""Synthetic G-code for the tests and the benchmark."""
from __future__ import annotations

import math
import random


def synthetic_job(moves: int = 3000, layers: int = 20, seed: int = 0,
                  nozzle: int = 210, bed: int = 60) -> list[str]:
    """A print-shaped file: heat-up, homing, ;LAYER: blocks of G1 moves, shutdown."""
    rng = random.Random(seed)
    out = [";FLAVOR:Marlin", f";LAYER_COUNT:{layers}", "M140 S%d" % bed, "M104 S%d" % nozzle,
           "G28 ; home", "M190 S%d" % bed, "M109 S%d" % nozzle, "G90", "M82", "G92 E0", ""]
    e = 0.0
    x, y = 100.0, 100.0
    per_layer = max(1, moves // layers)
    n = 0
    for layer in range(layers):
        out.append(f";LAYER:{layer}")
        out.append(f"G1 Z{0.2 * (layer + 1):.2f} F1200")
        for _ in range(per_layer if layer < layers - 1 else moves - n):
            nx = min(190.0, max(10.0, x + rng.uniform(-5, 5)))
            ny = min(190.0, max(10.0, y + rng.uniform(-5, 5)))
            e += math.hypot(nx - x, ny - y) * 0.033
            x, y = nx, ny
            out.append(f"G1 X{x:.3f} Y{y:.3f} E{e:.5f} F{rng.choice((1800, 2400, 3000))} ; move")
            n += 1
    out += ["M104 S0", "M140 S0", "M107", "G1 Z50 F1200", "M84"]
    return out


def short_moves(count: int, seed: int = 0, feed_mm_s: float = 40.0,
                seg: tuple[float, float] = (0.25, 0.5)) -> list[str]:
    """``count`` short extruding segments (seg mm long at feed_mm_s), a wandering path."""
    rng = random.Random(seed)
    # G92 puts the head at the path's start: no long travel move to wait for
    out = ["G90", "M82", "G92 X100 Y100 E0", f"G1 F{feed_mm_s * 60:.0f}"]
    x, y, e, heading = 100.0, 100.0, 0.0, 0.0
    for _ in range(count):
        heading += rng.uniform(-0.6, 0.6)
        d = rng.uniform(*seg)
        nx, ny = x + d * math.cos(heading), y + d * math.sin(heading)
        if not (20 < nx < 180 and 20 < ny < 180):
            heading += math.pi
            nx, ny = x - d * math.cos(heading - math.pi), y - d * math.sin(heading - math.pi)
        x, y = nx, ny
        e += d * 0.033
        out.append(f"G1 X{x:.3f} Y{y:.3f} E{e:.4f}")
    return out
