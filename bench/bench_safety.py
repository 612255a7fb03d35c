"""Benchmark of printer.safety.check_job: the check every print runs before
its first byte, against parsing the same job (printer.gcode.parse_job), in
the same run.

    python bench/bench_safety.py [FILE.gcode ...]

Without files: a synthetic job of 100 layers x 1000 moves.  With files
(say the wave's, from `qr3d slice examples/wave.json -o wave.gcode`): each.
"""

from __future__ import annotations

import random
import statistics
import sys
import time

from printer.gcode import parse_job
from printer.safety import MachineLimits, check_job

LIMITS = MachineLimits(300, 110, (0.0, 200.0), (0.0, 200.0), (0.0, 180.0))


def synthetic() -> list[str]:
    rnd = random.Random(5)
    lines = ["M140 S80", "M104 S275", "G28", "G1 Z5"]
    for layer in range(100):
        lines += [f";LAYER:{layer}", f"G0 F7200 Z{0.2 + 0.14 * layer:.3f}", "G92 E0"]
        lines += [f"G1 X{rnd.uniform(0, 200):.3f} Y{rnd.uniform(0, 200):.3f} E{k * 0.03:.5f}"
                  for k in range(1000)]
    return lines


def run(name: str, lines: list[str], repeat: int = 5) -> None:
    parse, check = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        job = parse_job(lines)
        parse.append(time.perf_counter() - t)
        t = time.perf_counter()
        check_job(job, LIMITS, source=name)
        check.append(time.perf_counter() - t)
    n = len(job)
    p, c = statistics.median(parse), statistics.median(check)
    print(f"{name}: {n} commands; parse {p:.3f} s, check {c:.3f} s "
          f"({c / n * 1e5:.3f} s per 100k, {c / p:.2f} x the parse)")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        for f in sys.argv[1:]:
            with open(f, encoding="utf-8", errors="replace") as fh:
                run(f, fh.read().splitlines())
    else:
        run("synthetic", synthetic())
