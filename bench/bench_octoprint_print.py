"""The wave, whole, through OctoPrint: uploaded, sliced by the qr3d plugin and
printed on OctoPrint's virtual printer to the end (too long for the test
suite, whose print test prints a small tag to the end).

    .venv/bin/python bench/bench_octoprint_print.py [--feed 1000]

Starts a real OctoPrint as tests/octoprint do (their conftest's set-up);
--feed is the M220 feed-rate multiplier sent before printing (the virtual
printer sleeps through each move; the G-code is unchanged).  Prints the
slice and print times, the lines, and OctoPrint's job state at the end.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "octoprint"), str(ROOT / "tests" / "lib")]

import conftest as op_setup  # noqa: E402  (tests/octoprint/conftest.py: the server set-up)
from test_octoprint import DONE, download, slice_request, upload  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feed", type=int, default=1000)
    a = ap.parse_args()
    base = Path(tempfile.mkdtemp(prefix="bench-octoprint-"))
    key = op_setup.write_basedir(base)
    port = op_setup._free_port()
    (base / "tmp").mkdir()
    env = dict(os.environ, PYTHONWARNINGS="ignore", TMPDIR=str(base / "tmp"))
    with open(base / "serve.log", "wb") as log:
        proc = subprocess.Popen(op_setup.serve_command(base, port), stdout=log,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
    op = op_setup.OctoPrint(f"http://127.0.0.1:{port}", key, base, proc)
    try:
        op_setup._wait_up(op, base / "serve.log")
        op.listen()
        op.post("/api/printer/command", json={"commands": ["M140 S80", "M104 S275"]})
        upload(op, "wave.json", (ROOT / "examples" / "wave.json").read_text())
        since, t = op.mark(), time.monotonic()
        r = slice_request(op, "wave.json", "wave.gcode", profile="zortrax-m200-abs")
        assert r.status_code == 202, r.text
        ev = op.wait_event(DONE, since=since, timeout=600, where=lambda p: p["stl"] == "wave.json")
        t_slice = time.monotonic() - t
        if ev["type"] != "SlicingDone":
            print(f"slicing: {ev}")
            return 1
        lines = len(download(op, "wave.gcode").splitlines())
        print(f"wave: sliced by the plugin in {t_slice:.0f} s, {lines} lines")
        op.post("/api/printer/command", json={"commands": [f"M220 S{a.feed}"]})
        since, t = op.mark(), time.monotonic()
        r = op.post("/api/files/local/wave.gcode", json={"command": "select", "print": True})
        assert r.status_code == 204, r.text
        done = op.wait_event(("PrintDone", "PrintFailed", "PrintCancelled"), since=since,
                             timeout=3600)
        t_print = time.monotonic() - t
        job = op.get("/api/job").json()
        print(f"print: {done['type']} after {t_print:.0f} s ({lines / t_print:.0f} lines/s); "
              f"completion {job['progress']['completion']}, file position "
              f"{job['progress']['filepos']} of {job['job']['file']['size']} bytes")
        return 0 if done["type"] == "PrintDone" else 1
    finally:
        op.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=20)


if __name__ == "__main__":
    sys.exit(main())
