"""Per-code time of `qr3d batch` against separate `qr3d slice` runs, in the
same run, and whether each batch G-code is the one its separate run writes.

    python bench/bench_batch.py                       # 50 codes on the wave (issue 12)
    python bench/bench_batch.py --codes 4 --part tag --workers 0

The separate runs are what a user without `qr3d batch` does: one part file
per payload and one `qr3d slice` process each (each reads and checks the
part, imports the stages, loads the compiled kernels).  The batch makes the
same codes and also checks each one from its own G-code's roads; its time per
code is its wall time over the codes.  `--separate N` times only N of the
separate runs (their time per code is steady) and compares those files.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "lib"))


def _doc(name: str) -> dict:
    from support.parts import example_doc, tag_doc
    return tag_doc() if name == "tag" else example_doc(name)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="wave", help="an example (wave, tablet, puck) or tag")
    ap.add_argument("--codes", type=int, default=50)
    ap.add_argument("--separate", type=int, default=None,
                    help="how many of the codes also get a separate run (default: all)")
    ap.add_argument("--workers", type=int, default=None,
                    help="the batch's --workers (default: its own default; 0: in one process)")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    a = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    doc = _doc(a.part)
    if a.part != "tag":
        doc["profile"] = doc.get("profile", "zortrax-m200-abs")
    payloads = [f"SN-{i:04d}" for i in range(1, a.codes + 1)]
    part = tmp / "part.json"
    part.write_text(json.dumps(doc))
    (tmp / "serials.txt").write_text("\n".join(payloads) + "\n")
    sets = [x for s in a.sets for x in ("--set", s)]
    qr3d = [sys.executable, "-m", "qr3d_slice"]

    n_sep = a.codes if a.separate is None else min(a.separate, a.codes)
    t = time.perf_counter()
    sep = {}
    for p in payloads[:n_sep]:
        d = json.loads(json.dumps(doc))
        d["qr"]["data"] = p
        f = tmp / f"sep-{p}.json"
        f.write_text(json.dumps(d))
        out = tmp / f"sep-{p}.gcode"
        subprocess.run([*qr3d, "slice", str(f), "-o", str(out), *sets], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        sep[p] = hashlib.sha256(out.read_bytes()).hexdigest()
    t_sep = (time.perf_counter() - t) / max(1, n_sep)

    t = time.perf_counter()
    cmd = [*qr3d, "batch", str(part), "--data", str(tmp / "serials.txt"), "-o", str(tmp / "out"),
           *sets] + ([] if a.workers is None else ["--workers", str(a.workers)])
    rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t_batch = (time.perf_counter() - t) / a.codes
    if rc.returncode not in (0, 3):
        print(rc.stderr, file=sys.stderr)
        return 1
    recs = [json.loads(x) for x in (tmp / "out" / "manifest.jsonl").read_text().splitlines()]
    same = sum(sep.get(r["payload"]) == r["sha256"] for r in recs if r["payload"] in sep)
    worker = [r["seconds"]["total"] for r in recs if r["status"] == "ok"]
    print(f"part {a.part}, {a.codes} codes ({' '.join(a.sets) or 'profile as is'})")
    print(f"  separate `qr3d slice` runs: {t_sep:7.2f} s per code ({n_sep} runs)")
    print(f"  `qr3d batch`:               {t_batch:7.2f} s per code (wall; embed, slice and "
          f"check from the G-code), {sum(worker) / max(1, len(worker)):.2f} s on a worker")
    stages = ("read", "embed", "solid", "slice", "toolpaths", "gcode", "check")
    rest = [r for r in recs if r["status"] == "ok"][1:] or recs   # after each worker's first
    mean = {k: sum(r["seconds"].get(k, 0.0) for r in rest) / max(1, len(rest)) for k in stages}
    print("  a code on a worker, mean:   " + ", ".join(f"{k} {v:.2f} s" for k, v in mean.items()))
    print(f"  speed-up per code:          {t_sep / t_batch:7.2f}x")
    print(f"  identical G-code (sha256):  {same} of {n_sep} compared")
    print(f"  readable: {sum(r['status'] == 'ok' for r in recs)} of {len(recs)}; files in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
