"""Wall time of `qr3d check examples/wave.json`, as a user runs it.

Each run is a fresh process (imports and numba's cache loads included), so
the figure is what the issue's "<= 3 s" is about.  The first run warms the
numba cache (a fresh install compiles the kernels once, ~10 s) and is
reported separately.  Beside it, in the same run, interleaved with the
checks: the floor no check can go below (a process that only imports what
the check imports), and a fixed pure-Python loop whose time says how busy
the shared host was at that moment.  A check's time scaled by the loop's
best time over its time next to that check estimates the check on a quiet
host.

Run by hand: python bench/bench_check.py [runs]
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHECK = [sys.executable, "-m", "qr3d_slice.cli", "check", str(ROOT / "examples" / "wave.json")]
IMPORTS = [sys.executable, "-c", "import qr3d_slice.cli, qr3d_slice.check.scene, "
           "qr3d_slice.check.camera, qr3d_slice.check.embedded, qr3d_slice.check.decode, "
           "qr3d_slice.embed.pipeline, cv2, numba"]
LOOP = [sys.executable, "-c", "s = 0\nfor i in range(10_000_000): s += i"]


def timed(cmd) -> tuple[float, str]:
    t = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if done.returncode != 0:
        sys.exit(f"{cmd} exited {done.returncode}:\n{done.stderr}")
    return wall, done.stdout


def stages(out: str) -> str:
    emb = re.search(r"embedded in memory in ([\d.]+) s", out)
    fld = re.search(r"height field \S+ in ([\d.]+) s", out)
    ren = re.search(r"render \+ decode ([\d.]+) s", out)
    return (f"embed {emb.group(1) if emb else '?'} s, field {fld.group(1) if fld else '?'} s, "
            f"render+decode {ren.group(1) if ren else '?'} s")


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    first, out = timed(CHECK)
    print(f"first run (numba cache warm-up if the install is fresh): {first:.2f} s")
    walls, floors, loops = [], [], []
    for _ in range(runs):
        loops.append(timed(LOOP)[0])
        w, out = timed(CHECK)
        walls.append(w)
        floors.append(timed(IMPORTS)[0])
        print(f"  check {w:.2f} s ({stages(out)}); reference loop {loops[-1]:.2f} s")
    quiet = sorted(w * min(loops) / lp for w, lp in zip(walls, loops))
    med = sorted(walls)[runs // 2]
    fmed = sorted(floors)[runs // 2]
    print(f"check of the wave: min {min(walls):.2f} s, median {med:.2f} s, max {max(walls):.2f} s "
          f"over {runs} runs (target 3 s: median at {med / 3.0:.0%})")
    print(f"scaled to a quiet host (reference loop {min(loops):.2f} s): median {quiet[runs // 2]:.2f} s, "
          f"max {quiet[-1]:.2f} s")
    print(f"imports alone: median {fmed:.2f} s; the check's own work {med - fmed:.2f} s")


if __name__ == "__main__":
    main()
