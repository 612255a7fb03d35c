"""Streaming throughput against the link's limit, on the simulated Marlin.

    .venv/bin/python bench/bench_stream.py [--lines 20000] [--baud 250000 115200] [--mode safe fast]
                                            [--drop-ok 0.01]

Streams short extruding moves (0.25-0.5 mm at 40 mm/s) through sim:// with
the byte rate emulated in both directions (baud/10 bytes per second).  The
simulated clock runs sped up so that a move takes 0.8 of the time its line
needs on the wire: the link, not the printer, is the bottleneck.

Reported per run:
  lines/s      job lines acknowledged per second (handshake excluded)
  limit        baud/10 / mean bytes per line sent (N, checksum, newline included)
  planner      seconds the simulated planner sat empty while lines remained
               (between its first and last move), and that as a share of the run;
               since a move lasts 0.8 of its line's wire time, a host that keeps the
               link saturated leaves it empty 20 % of the time, no less

  lost oks     with --drop-ok P (default 0.01) every run is made twice, clean and with
               that share of the firmware's oks lost, and the second time is
               compared with the first (a lost ok used to cost a full --timeout)

Reference: Printrun's printcore reaches about 63 % of the limit at 250000
baud and 71 % at 115200.
"""
from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import serial  # noqa: E402

import printer.registration  # noqa: E402,F401
from printer.gcode import parse_job  # noqa: E402
from printer.link import Link  # noqa: E402
from printer.protocol import frame  # noqa: E402
from printer.protocol_sim import REGISTRY  # noqa: E402
from printer.sample import short_moves  # noqa: E402

PRINTCORE = {250000: 0.63, 115200: 0.71}
MOVE_S = 0.375 / 40.0            # mean segment length / feedrate (simulated seconds)
_runs = itertools.count()


def run(lines: list[str], baud: int, fast: bool, window: int | None = None, drop_ok: float = 0.0,
        seed: int = 1) -> dict:
    job = parse_job(lines)
    mean_bytes = sum(len(frame(i + 2, c.text)) + 1 for i, c in enumerate(job.commands)) / len(job)
    wire_s = mean_bytes * 10.0 / baud
    speed = MOVE_S / (0.8 * wire_s)
    name = f"bench-{baud}-{int(fast)}-{next(_runs)}"    # a new board each run (a name is a board)
    port = serial.serial_for_url(f"sim://?baud={baud}&speed={speed:.3f}&boot=0.05&name={name}"
                                 f"&drop_ok={drop_ok}&seed={seed}", baudrate=baud)
    try:
        link = Link(port, fast=fast, timeout=5.0, max_inflight=window if fast else None)
        link.connect(boot_wait=2.0, quiet=0.1)
        b0, s0 = link.stats.bytes_sent, link.stats.sent
        t0 = time.monotonic()
        stats = link.stream(job)
        elapsed = time.monotonic() - t0
    finally:
        port.close()
    fw = REGISTRY[name]
    sent_mean = (stats.bytes_sent - b0) / max(1, stats.sent - s0)
    limit = baud / 10.0 / sent_mean
    rate = len(job) / elapsed
    return dict(baud=baud, mode="fast" if fast else "safe", lines=len(job), elapsed=elapsed,
                rate=rate, limit=limit, share=rate / limit, mean_bytes=sent_mean, speed=speed,
                idle=fw.planner_idle_s, underruns=fw.underruns, resends=stats.resends,
                recoveries=stats.recoveries, overflow=fw.stats["rx_overflow"],
                lost=fw.stats["oks_dropped"], early=stats.early, late=stats.late,
                timeouts=stats.timeouts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lines", type=int, default=20000)
    ap.add_argument("--baud", type=int, nargs="+", default=[250000, 115200])
    ap.add_argument("--mode", nargs="+", default=["safe", "fast"], choices=["safe", "fast"])
    ap.add_argument("--window", type=int, default=None, help="fast mode: lines in flight (default: the link's)")
    ap.add_argument("--drop-ok", type=float, default=0.01,
                    help="also run each with this share of oks lost and compare (0: clean runs only)")
    a = ap.parse_args(argv)
    lines = short_moves(a.lines, seed=1)
    print(f"{a.lines} moves of 0.25-0.5 mm at 40 mm/s; sim time sped up so a move takes 0.8 of its "
          "line's wire time (so the planner is empty >= 20 % of the time even with a perfect host)")
    print(f"{'baud':>7} {'mode':>4} {'oks lost':>8} {'lines':>6} {'time s':>7} {'lines/s':>8} {'limit':>7} "
          f"{'% limit':>8} {'printcore':>9} {'B/line':>6} {'planner empty s':>16} {'resends':>7} "
          f"{'vs clean':>8}")
    worst = 0.0
    for baud in a.baud:
        for mode in a.mode:
            clean = None
            for drop in [0.0] + ([a.drop_ok] if a.drop_ok > 0 else []):
                r = run(lines, baud, mode == "fast", a.window, drop_ok=drop)
                ref = PRINTCORE.get(baud)
                lost = f"{r['lost']}" if drop else "-"
                vs = ""
                if clean is None:
                    clean = r["elapsed"]
                else:
                    worst = max(worst, r["elapsed"] / clean - 1)
                    vs = f"{100 * (r['elapsed'] / clean - 1):+.1f}%"
                print(f"{r['baud']:>7} {r['mode']:>4} {lost:>8} {r['lines']:>6} {r['elapsed']:>7.1f} "
                      f"{r['rate']:>8.1f} {r['limit']:>7.1f} {100 * r['share']:>7.1f}% "
                      f"{'' if ref is None else f'{100 * ref:.0f}%':>9} {r['mean_bytes']:>6.1f} "
                      f"{r['idle']:>8.2f} ({100 * r['idle'] / r['elapsed']:4.1f}%) {r['resends']:>7} {vs:>8}",
                      flush=True)
                if drop:
                    print(f"{'':>13} lost oks found by early probes: {r['early']} (of which only late: "
                          f"{r['late']}); full timeouts: {r['timeouts']}")
                if r["overflow"]:
                    print(f"  warning: {r['overflow']} bytes overflowed the simulated RX buffer")
    if a.drop_ok > 0:
        print(f"worst slowdown with {100 * a.drop_ok:g} % of oks lost: {100 * worst:+.1f}% (goal: within 10 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
