"""Soak: one large job through every fault at once, resumed as the host advises.

    .venv/bin/python bench/bench_soak.py [job.gcode] [--moves 20000] [--baud 250000] [--fast]
                                          [--no-advanced-ok] [--printer-bound] [--seed 1]

The job (the file given, else printer.sample.synthetic_job with --moves moves)
is streamed to a simulated Marlin with 1 % corrupted lines, 1 % lost oks and
1 % garbage lines; part-way the USB link drops with the board still running,
later the board resets (watchdog) with the port open.  Each time the run
fails, the next run resumes with the --resume-from-line the error advised
(StreamOptions(z_unmoved=True): the simulated head did not move).  Then:

  exactly once   the simulator's log -- what it executed, minus what the reset
                 undid -- mapped to the job's lines by the line numbers each run
                 sent them with (so repeated texts cannot fool it; preambles,
                 polls and fills are the host's): every line once, in order
  time           the three runs together against one clean run of the same job
                 on a clean link (same byte rate and speed), measured here; the
                 part spent on the resumes' reconnect waits and re-heating is
                 shown apart: it is the price of a reset, not of the link

Byte rate emulated both ways; simulated time sped up so an average move takes
0.8 of its line's wire time, as in bench_stream.py (--printer-bound: 1.5, the
planner then stays full).  With ADVANCED_OK (the default here; Marlin's is off)
the ok says how full the planner is, so the host knows exactly which
acknowledged moves a reset loses; without it (--no-advanced-ok) it must assume
up to 15, and unless the planner was full the resume repeats the moves among
them that had run -- counted as duplicates.
"""
from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import printer.host as host  # noqa: E402
from printer import JobFailed, StreamOptions, stream  # noqa: E402
from printer.gcode import parse_job  # noqa: E402
from printer.motion import motions  # noqa: E402
from printer.protocol import frame  # noqa: E402
from printer.protocol_sim import REGISTRY  # noqa: E402
from printer.sample import synthetic_job  # noqa: E402

_names = itertools.count()
_links: list = []


class _Recording(host.Link):
    """The host's links, kept: their histories say which job line each number carried."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        _links.append(self)


def sim_speed(texts: list[str], baud: int, move_share: float) -> float:
    """Simulated seconds per real second so a mean move lasts move_share of its line's wire time."""
    ms = [m.seconds for m in motions(texts) if m.move]
    mean_move = sum(ms) / max(1, len(ms))
    mean_bytes = sum(len(frame(i + 2, t)) + 1 for i, t in enumerate(texts)) / len(texts)
    return mean_move / (move_share * mean_bytes * 10.0 / baud)


def judge(fw, texts: list[str], links: list) -> tuple[int, int, int, int | None]:
    """(lines run in order, repeated, missing, first line out of place) against the job.

    ``links[s]`` is the Link of the port's s-th opening.  A numbered entry is the job
    line its run sent with that number (or a poll, a fill, the preamble: the host's);
    an unnumbered one that is a job line is the line whose number its run filled
    (noise had turned its N into n, or a drain cut it: it ran, once, unnumbered)."""
    fills = {s: sorted((l.n, l.job) for l in link.history.values() if l.kind == "fill" and l.job is not None)
             for s, link in enumerate(links)}
    order = []
    for e in fw.executed:
        if e.session >= len(links) or not e.known:
            continue
        link = links[e.session]
        if e.n is not None:
            h = link.history.get(e.n)
            if h is not None and h.kind == "job" and h.text == e.text:
                order.append(h.job)
            continue
        pending = fills[e.session]
        for i, (_, job) in enumerate(pending):
            if texts[job] == e.text:
                order.append(job)
                del pending[i]
                break
    seen: set[int] = set()
    repeated = 0
    first_bad = None
    for k, job in enumerate(order):
        if job in seen:
            repeated += 1
        elif k and job < order[k - 1] and first_bad is None:
            first_bad = job + 1
        seen.add(job)
        if job != k and first_bad is None:
            first_bad = min(job, k) + 1
    missing = len(texts) - len(seen)
    in_order = next((k for k, job in enumerate(order) if job != k), len(order))
    return in_order, repeated, missing, first_bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gcode", nargs="?", help="a G-code file (e.g. the sliced wave); default: synthetic")
    ap.add_argument("--moves", type=int, default=20000)
    ap.add_argument("--baud", type=int, default=250000)
    ap.add_argument("--fast", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-advanced-ok", action="store_true")
    ap.add_argument("--printer-bound", action="store_true")
    ap.add_argument("--log", help="append the host's transcripts of the fault runs to this file")
    ap.add_argument("--boot-wait", type=float, default=0.5,
                    help="seconds of silence that mean a board did not reset on opening (the host's "
                         "default is 3 s for real boards; the simulated one boots in 0.05 s)")
    a = ap.parse_args(argv)
    host.BOOT_WAIT = a.boot_wait
    host.Link = _Recording
    if a.gcode:
        with open(a.gcode, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
        source = a.gcode
    else:
        lines = synthetic_job(moves=a.moves, layers=max(1, a.moves // 200), seed=a.seed)
        source = f"synthetic_job({a.moves} moves)"
    texts = [c.text for c in parse_job(lines).commands]
    n = len(texts)
    speed = sim_speed(texts, a.baud, 1.5 if a.printer_bound else 0.8)
    adv = 0 if a.no_advanced_ok else 1
    base = f"baud={a.baud}&speed={speed:.4f}&boot=0.05&advanced_ok={adv}&seed={a.seed}"
    opts = dict(fast=a.fast, baud=a.baud, timeout=10.0)
    print(f"{source}: {n} command lines; {a.baud} baud, {'fast' if a.fast else 'safe'} mode, "
          f"simulated time x{speed:.1f}, ADVANCED_OK {'on' if adv else 'off'}", flush=True)

    t0 = time.monotonic()
    clean = stream(lines, f"sim://?{base}&name=soak-clean-{next(_names)}", StreamOptions(**opts),
                   progress=False)
    t_clean = time.monotonic() - t0
    print(f"clean run: {t_clean:.1f} s ({clean.recoveries} recoveries)", flush=True)

    name = f"soak-{next(_names)}"
    # numbered lines counted by the simulator: M110, the polls, the job
    drop_at, reset_at = int(0.35 * n), int(0.7 * n)
    url = (f"sim://?{base}&name={name}&corrupt=0.01&drop_ok=0.01&noise=0.01"
           f"&drop_after={drop_at}&reset_after={reset_at}")
    runs, resume, spent_waiting = [], 1, 0.0
    _links.clear()
    t0 = time.monotonic()
    for attempt in range(6):
        t_run = time.monotonic()
        try:
            report = stream(lines, url if attempt == 0 else f"sim://?name={name}",
                            StreamOptions(resume_from_line=resume, z_unmoved=True, log=a.log, **opts),
                            progress=False)
        except JobFailed as e:
            runs.append((time.monotonic() - t_run, f"failed: {e.reason} -> resume at {e.resume_from_line} "
                                                 f"(board reset: {e.board_reset})"))
            resume = e.resume_from_line
            continue
        runs.append((time.monotonic() - t_run,
                     f"done from line {report.resumed_from or 1} (board reset: {report.board_reset}, "
                     f"skipped {report.skipped}, preamble {len(report.preamble)} lines; "
                     f"{report.resends} resends, {report.recoveries} recoveries)"))
        break
    t_faults = time.monotonic() - t0
    fw = REGISTRY[name]
    for i, (secs, what) in enumerate(runs, 1):
        print(f"run {i}: {secs:6.1f} s  {what}")
    if len(runs) > 1:
        # what the resumes cost apart from the link: the boot waits and the preamble's heating
        spent_waiting = (len(runs) - 1) * a.boot_wait
        pre_s = 0.0
        for s, link in enumerate(_links):     # the preambles' time: heating, homing
            pre = {l.n for l in link.history.values() if l.kind == "pre"}
            ent = [e for e in fw.executed if e.session == s and e.n in pre]
            if ent:
                pre_s += (ent[-1].t - ent[0].t) / speed
        print(f"  of which reconnect waits {spent_waiting:.1f} s, preambles (re-heating, homing) "
              f"{pre_s:.1f} s")
    else:
        pre_s = 0.0
    stats = fw.stats
    print(f"faults seen: {stats['line_errors']} line errors, {stats['oks_dropped']} oks lost, "
          f"{fw.resets} reset(s) ({len(fw.lost)} executed commands undone), "
          f"{fw.session + 1} openings of the port")
    in_order, dup, missing, bad = judge(fw, texts, _links)
    verdict = "yes" if (dup, missing, bad) == (0, 0, None) else "NO"
    print(f"exactly once: {verdict} ({in_order} of {n} in order, {dup} repeated, {missing} missing"
          + (f"; first out of place: line {bad}" if bad else "") + ")")
    link = t_faults - spent_waiting - pre_s
    print(f"time: {t_faults:.1f} s with the faults vs {t_clean:.1f} s clean: "
          f"{100 * (t_faults / t_clean - 1):+.1f}%; without the reconnect waits and preambles "
          f"{link:.1f} s: {100 * (link / t_clean - 1):+.1f}% (goal: within 10 %)")
    return 0 if verdict == "yes" else 1


if __name__ == "__main__":
    sys.exit(main())
