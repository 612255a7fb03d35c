"""The batch driver: hand the rows to an engine, write each finished code and
its manifest row, report progress.

Engines:

* `DaskEngine`: Dask distributed.  By default a `LocalCluster` of worker
  processes on this machine (one thread each: the stages are numpy/numba
  bound and hold the GIL much of the time), or, with an address, an existing
  cluster (``dask scheduler`` / ``dask worker``; workers need only qr3d
  installed).  A worker that dies mid-task loses its tasks to the scheduler,
  which runs them again on another worker; the driver sees each task's
  result once, so each manifest row is written once.
* `InlineEngine`: this process, one row after another (``--workers 0``):
  no cluster, for debugging and for small runs.

The driver keeps a bounded window of tasks in flight (a few per worker
thread), so a list of 100 000 payloads is not 100 000 futures and G-codes
held at once; results are written by the driver (the only writer of the
output folder), so workers need no access to it.
"""

from __future__ import annotations

import hashlib
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

from ..atomic import write_outputs
from .manifest import Manifest, file_name, now_iso
from .payloads import Row
from .plate import PlateOptions, PlateWriter
from .work import STATUS_FAILED, STATUS_OK, STATUS_UNREADABLE, PartSource, run_code


@dataclass
class Options:
    until_readable: bool = False
    require: str = "any"
    png: bool = False
    plate: PlateOptions | None = None    # --plate: codes packed on beds


class InlineEngine:
    name = "this process"
    threads = 1

    def results(self, src: PartSource, rows: Iterable[Row], opts: Options) -> Iterator[dict]:
        for r in rows:
            yield run_code(src, r.row, r.payload, until_readable=opts.until_readable,
                           require=opts.require, png=opts.png, plan=opts.plate is not None)

    def close(self) -> None:
        pass


class DaskEngine:
    def __init__(self, scheduler: str | None = None, workers: int | None = None,
                 say: Callable[[str], None] = lambda s: None):
        import logging

        from distributed import Client, LocalCluster
        self.cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="30s")
            self.name = f"the cluster at {scheduler}"
        else:
            import os
            n = workers or max(1, os.cpu_count() or 1)
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            self.name = f"a local cluster of {n} worker process{'es' if n > 1 else ''}"
        info = self.client.scheduler_info()
        self.threads = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def results(self, src: PartSource, rows: Iterable[Row], opts: Options) -> Iterator[dict]:
        import pickle

        from distributed import as_completed
        c = self.client
        arg = src
        if len(pickle.dumps(src)) > 64 * 1024:    # one copy per worker, not per task
            arg = c.scatter(src, broadcast=True, hash=False)
        window = 2 * self.threads + 2
        todo = iter(rows)
        meta = {}
        ac = as_completed()

        def submit_next() -> bool:
            r = next(todo, None)
            if r is None:
                return False
            f = c.submit(run_code, arg, r.row, r.payload, until_readable=opts.until_readable,
                         require=opts.require, png=opts.png, plan=opts.plate is not None,
                         key=f"qr3d-code-{src.token[:12]}-{r.row}-{time.time_ns()}", pure=False)
            meta[f.key] = r
            ac.add(f)
            return True

        for _ in range(window):
            if not submit_next():
                break
        for f in ac:
            r = meta.pop(f.key)
            try:
                res = f.result()
            except Exception as e:        # KilledWorker (it killed workers again and again), lost data
                res = {"row": r.row, "payload": r.payload, "status": STATUS_FAILED,
                       "error": f"the cluster lost the task: {type(e).__name__}: {e}",
                       "decoders": {}, "seconds": {}, "gcode_z": None, "png": None, "worker": ""}
            f.release()
            submit_next()
            yield res

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


@dataclass
class Progress:
    total: int
    skipped: int
    say: Callable[[str], None]
    done: int = 0
    failed: int = 0
    t0: float = field(default_factory=time.monotonic)
    tty: bool = False

    def update(self, last: dict | None = None) -> None:
        el = time.monotonic() - self.t0
        todo = self.total - self.skipped
        rate = self.done / el if el > 0 and self.done else 0.0
        left = todo - self.done
        eta = f"{_dur(left / rate)}" if rate > 0 else "?"
        bar = ""
        if self.tty:
            k = int(30 * (self.done + self.skipped) / max(1, self.total))
            bar = "[" + "#" * k + "." * (30 - k) + "] "
        line = (f"batch: {bar}{self.done + self.skipped}/{self.total} rows"
                + (f" ({self.skipped} done before)" if self.skipped else "")
                + f", {self.failed} failed, {rate * 60:.1f} rows/min, ETA {eta}")
        if last is not None and last.get("status") != STATUS_OK:
            line += f"; row {last['row']}: {last['status']}" + (
                f": {last['error']}" if last.get("error") else "")
        self.say(line)


def _dur(s: float) -> str:
    s = int(round(s))
    if s < 90:
        return f"{s} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


@dataclass
class Summary:
    rows: int = 0
    skipped: int = 0
    ok: int = 0
    unreadable: int = 0
    failed: int = 0
    seconds: float = 0.0
    per_code_s: list = field(default_factory=list)


def run_batch(src: PartSource, rows: list[Row], manifest: Manifest, folder: Path,
              engine_for: Callable[[int], object], opts: Options,
              say: Callable[[str], None]) -> Summary:
    """Do every row the manifest does not have yet, on `engine_for(number of
    rows to do)` (made only when there is work, closed here); the manifest is
    flushed (all rows finished so far) when this returns or raises."""
    t0 = time.monotonic()
    width = max(5, len(str(max(r.row for r in rows))))
    todo = [r for r in rows if not manifest.done(r.row, r.payload)]
    done_rows = {r.row for r in rows} - {r.row for r in todo}
    manifest.keep_only(done_rows)
    s = Summary(rows=len(rows), skipped=len(done_rows))
    prog = Progress(len(rows), s.skipped, say, tty=sys.stderr.isatty())
    by_row = {r.row: r for r in rows}
    if s.skipped:
        say(f"batch: {s.skipped} of {len(rows)} rows are done already (their files match the "
            f"manifest's sha256): resuming")
    engine = None
    try:
        manifest.flush()
        if todo:
            engine = engine_for(len(todo))
            say(f"batch: {len(todo)} rows to do on {engine.name}")
            plates = None
            if opts.plate is not None:
                last = max((int(r.get("plate") or 0) for r in manifest.records.values()), default=0)
                plates = PlateWriter(opts.plate, folder, [r.row for r in todo], last + 1, opts.png)

            def count(rec: dict) -> None:
                manifest.add(rec)
                st = rec["status"]
                s.ok += st == STATUS_OK
                s.unreadable += st == STATUS_UNREADABLE
                s.failed += st == STATUS_FAILED
                if st == STATUS_OK and "total" in rec["seconds"]:
                    s.per_code_s.append(rec["seconds"]["total"])
                prog.done += 1
                prog.failed += st != STATUS_OK
                prog.update(rec)

            for res in engine.results(src, todo, opts):
                readable = res["status"] == STATUS_OK
                if plates is None or not readable:
                    count(_record(res, by_row[res["row"]], folder, width, opts))
                if plates is not None:
                    for g, codes in plates.add(res, readable):
                        for rec in _plate_records(plates, g, codes, by_row, opts):
                            count(rec)
    finally:
        try:
            manifest.flush()
        finally:
            if engine is not None:
                engine.close()
        s.seconds = time.monotonic() - t0
    return s


def _plate_records(plates: PlateWriter, g: int, codes: list[dict], by_row: dict,
                   opts: Options) -> list[dict]:
    """Write plate g (G-code, picture), atomically; its codes' manifest records."""
    outputs, fields = plates.write(g, codes)
    write_outputs(outputs)
    sha = hashlib.sha256(outputs[0][1]).hexdigest()
    recs = []
    for res in codes:
        rec = _base_record(res, by_row[res["row"]])
        rec.update(fields[res["row"]], sha256=sha)
        if opts.png and len(outputs) > 1:
            rec["png"] = outputs[1][0].name
        recs.append(rec)
    return recs


def _base_record(res: dict, row: Row) -> dict:
    return {"row": row.row, "payload": row.payload, "columns": dict(row.carried),
            "file": "", "sha256": "", "status": res["status"], "readable": res.get("readable"),
            "decoders": res.get("decoders", {}), "contrast": res.get("contrast"),
            "error": res.get("error", ""), "worker": res.get("worker", ""),
            "seconds": {k: round(v, 3) for k, v in res.get("seconds", {}).items()},
            "finished": now_iso()}


def _record(res: dict, row: Row, folder: Path, width: int, opts: Options) -> dict:
    """Write the row's G-code (and picture), atomically; the manifest record."""
    rec = _base_record(res, row)
    if res.get("gcode_z") is not None:
        data = zlib.decompress(res["gcode_z"])
        sha = hashlib.sha256(data).hexdigest()
        if res.get("gcode_sha256") and res["gcode_sha256"] != sha:
            rec.update(status=STATUS_FAILED, error="the G-code arrived damaged (sha256 differs)")
            return rec
        name = file_name(row.row, row.payload, res["status"], width)
        outputs = [(folder / name, data)]
        if opts.png and res.get("png"):
            png = name.rsplit(".gcode", 1)[0] + ".png"
            outputs.append((folder / png, res["png"]))
            rec["png"] = png
        write_outputs(outputs)
        rec.update(file=name, sha256=sha)
    return rec
