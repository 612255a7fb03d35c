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

# Host-side lines that are not part of any job (filtered from firmware logs).
HOST_LINES = ("M105",)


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


def stream(url, lines, *, fast=False, timeout=0.1, start=0, **kw):
    port = serial.serial_for_url(url)
    try:
        link = Link(port, fast=fast, timeout=timeout, **kw)
        link.connect(boot_wait=1.0, quiet=0.05)
        stats = link.stream(parse_job(lines), start)
    finally:
        port.close()
    return link, stats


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
