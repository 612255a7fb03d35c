"""`qr3d batch --scheduler`: against a real distributed set-up started here on
localhost (a scheduler and two worker processes), with one worker killed
while it makes a code: its task is run again on the other, and each row
appears in the manifest exactly once."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

DASK = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
WORKER = [sys.executable, "-m", "distributed.cli.dask_worker"]


def _wait(cond, timeout, what):
    t = time.monotonic() + timeout
    while time.monotonic() < t:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_killed_worker_loses_no_row_and_doubles_none(part, fast, tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs = []
    # every process starts outside the repository: `python -m qr3d_slice` from
    # its top would import the source tree, not the installed package (whose
    # bundled profiles are package data)
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        procs.append(subprocess.Popen([*DASK, "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      **quiet))
        _wait(lambda: sched_file.exists() and sched_file.stat().st_size > 0, 60, "the scheduler")
        address = json.loads(sched_file.read_text())["address"]
        workers = [subprocess.Popen([*WORKER, "--scheduler-file", str(sched_file), "--nthreads",
                                     "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
                                    **quiet) for i in range(2)]
        procs += workers
        client = distributed.Client(address, timeout="60s")
        _wait(lambda: len(client.scheduler_info()["workers"]) == 2, 60, "two workers")
        pid_of = client.run(os.getpid)                  # worker address -> its process id

        payloads = [f"SN-{i}" for i in range(1, 5)]
        data = tmp_path / "serials.txt"
        data.write_text("\n".join(payloads) + "\n")
        out = tmp_path / "out"
        batch = subprocess.Popen([sys.executable, "-m", "qr3d_slice", "batch", str(part),
                                  "--data", str(data), "-o", str(out), "--scheduler", address,
                                  *fast], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, cwd=tmp_path)
        procs.append(batch)

        # kill w0 while it is making a code (a task is processing on it)

        def busy_w0():
            info = client.scheduler_info()["workers"]
            proc = client.processing()
            for addr, w in info.items():
                keys = [k for k in proc.get(addr, ()) if str(k).startswith("qr3d-code-")]
                if w.get("name") == "w0" and keys:
                    return pid_of.get(addr), int(str(keys[0]).split("-")[3])
            return None

        pid, lost_row = _wait(busy_w0, 120, "w0 to start a code")
        time.sleep(1.0)                          # well into the embedding or slicing
        victim = workers[0]
        assert pid == victim.pid
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)

        _, err = batch.communicate(timeout=400)
        assert batch.returncode == 0, err
        recs = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
        assert [r["row"] for r in recs] == [1, 2, 3, 4]        # each row once
        assert [r["payload"] for r in recs] == payloads
        assert all(r["status"] == "ok" for r in recs)
        import hashlib
        for r in recs:
            assert hashlib.sha256((out / r["file"]).read_bytes()).hexdigest() == r["sha256"]
        survivor = next(w for a, w in client.scheduler_info()["workers"].items())
        assert survivor.get("name") == "w1"
        # the row w0 was making when it died was made again, by w1
        assert recs[lost_row - 1]["worker"].endswith(f":{workers[1].pid}")
        assert len([p for p in out.iterdir() if p.suffix == ".gcode"]) == 4
        client.close()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
