"""Helpers for the printer tests: streaming to sim://, firmware log checks,
synthetic jobs."""
import functools
import itertools
import types

import serial

import printer.registration  # noqa: F401  (registers sim://)
from printer.gcode import parse_job
from printer.link import Link
from printer.protocol_sim import REGISTRY
from printer.sample import synthetic_job

_names = itertools.count()

# Host-side lines that are not part of any job (filtered from firmware logs):
# polls and fills, and the M108 that opens the Ctrl-C shutdown.
HOST_LINES = ("M105", "M108")


def fresh_name(tag="t"):
    return f"{tag}{next(_names)}"


def sim_url(name, **params):
    q = {"speed": 1000, "boot": 0.01, **params, "name": name}
    return "sim://?" + "&".join(f"{k}={v}" for k, v in q.items())


def job_texts(lines):
    return [c.text for c in parse_job(lines).commands]


def executed_texts(fw):
    """What the firmware ran, minus host housekeeping (M110, polls, fences)."""
    return [e.text for e in fw.executed
            if e.known and e.text not in HOST_LINES and not e.text.startswith("M110")]


def job_log(fw, preambles=None):
    """executed_texts across every opening of the port, without each resumed run's
    preamble ({session: preamble}): the first commands that session ran.  A reset has
    already moved what it undid to fw.lost, so this is what the printer really did."""
    skip = {s: list(p) for s, p in (preambles or {}).items()}
    out = []
    for e in fw.executed:
        if not e.known or e.text in HOST_LINES or e.text.startswith("M110"):
            continue
        if skip.get(e.session):
            assert e.text == skip[e.session].pop(0), (e, "expected the preamble first")
            continue
        out.append(e.text)
    assert not any(skip.values()), ("preamble lines that never ran", skip)
    return out


def stream(url, lines, *, fast=False, timeout=0.1, start=0, boot_wait=1.0, **kw):
    port = serial.serial_for_url(url)
    try:
        link = Link(port, fast=fast, timeout=timeout, **kw)
        link.connect(boot_wait=boot_wait, quiet=0.05)
        stats = link.stream(parse_job(lines), start)
    finally:
        port.close()
    return link, stats


def slow_moves(count, mm=40.0, feed_mm_s=20.0):
    """A job the printer, not the link, is slow at: ``count`` long moves back and forth
    (2 s each at speed=1, 2 ms at the tests' speed=1000), so the planner is always full.
    No heating: the tests need no wait."""
    out = ["G28", "G90", "M82", "G92 E0", f"G1 Z0.3 F{feed_mm_s * 60:.0f}"]
    for i in range(count):
        x = 50.0 + (mm if i % 2 == 0 else 0.0)
        out.append(f"G1 X{x:.1f} Y{50 + 0.1 * i:.1f} E{0.5 * (i + 1):.2f}")
    return out


def firmware(name):
    return REGISTRY[name]


def args(port, **kw):
    base = dict(port=port, baud=None, fast=False, resume_from_line=1, log=None, timeout=0.3)
    base.update(kw)
    return types.SimpleNamespace(**base)



@functools.cache
def job3000():
    """A synthetic job of 3000 moves in 15 layers (printer.sample)."""
    return synthetic_job(moves=3000, layers=15, seed=7)


@functools.cache
def job1500():
    return synthetic_job(moves=1500, layers=10, seed=11)
