"""The batch's manifest: which payload is in which file, and whether it reads.

``out/manifest.jsonl`` (one JSON object a row: the record) and
``out/manifest.csv`` (the same, flat: one column per decoder and per time)
are rewritten together, all or none (atomic.write_outputs), as rows finish:
an interrupted batch leaves a manifest that is true (every row it lists is
done and its file holds what its sha256 says), if possibly short of the last
second's rows, which a rerun does again.  Rows are listed in row order.

Resuming: a row is done when the manifest lists it for the same batch (the
same part, settings and payload), with a file that exists and matches its
sha256; everything else is (re)done.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
import time
from pathlib import Path

from ..atomic import write_outputs

JSONL, CSV = "manifest.jsonl", "manifest.csv"
TIMES = ("embed", "solid", "slice", "toolpaths", "gcode", "check", "total")


def slug(payload: str, n: int = 40) -> str:
    """A file-name-safe hint of the payload (the row number makes it unique)."""
    s = re.sub(r"^[a-z][a-z0-9+.-]*://", "", payload, flags=re.I)
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", s).strip("._-")
    return s[:n].rstrip("._-") or "code"


def file_name(row: int, payload: str, status: str, width: int = 5) -> str:
    stem = f"{row:0{width}d}-{slug(payload)}"
    return f"{stem}.unreadable.gcode" if status == "unreadable" else f"{stem}.gcode"


def sha256_file(path: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


class Manifest:
    def __init__(self, folder: Path, batch: str, carried: list[str], decoders: list[str], *,
                 min_interval_s: float = 1.0):
        self.folder = Path(folder)
        self.batch = batch
        self.carried = list(carried)
        self.decoders = list(decoders)
        self.records: dict[int, dict] = {}
        self.min_interval_s = min_interval_s
        self._dirty = False
        self._last = 0.0
        self._cost = 0.0

    # ------------------------------------------------------------ resuming
    def load(self) -> list[str]:
        """Read the manifest a previous run left; returns warnings."""
        warnings = []
        p = self.folder / JSONL
        if not p.exists():
            return warnings
        try:
            lines = p.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as e:
            return [f"{p}: cannot read the previous manifest ({e}); every row is done again"]
        for k, line in enumerate(lines, 1):
            try:
                rec = json.loads(line)
                self.records[int(rec["row"])] = rec
            except (ValueError, KeyError, TypeError):
                warnings.append(f"{p}: line {k}: not a manifest record; that row is done again")
        return warnings

    def done(self, row: int, payload: str) -> bool:
        """The row is in the manifest for this batch and payload, and its file
        exists and matches its sha256."""
        rec = self.records.get(row)
        if (rec is None or rec.get("batch") != self.batch or rec.get("payload") != payload
                or not rec.get("file") or not rec.get("sha256")):
            return False
        return sha256_file(self.folder / rec["file"]) == rec["sha256"]

    def keep_only(self, rows: set[int]) -> None:
        """Forget records of rows not done (they are done again, or no longer in the list)."""
        self.records = {r: v for r, v in self.records.items() if r in rows}
        self._dirty = True

    # ------------------------------------------------------------ recording
    def add(self, rec: dict) -> None:
        rec = dict(rec, batch=self.batch)
        self.records[int(rec["row"])] = rec
        self._dirty = True
        self.flush(force=False)

    def flush(self, force: bool = True) -> None:
        """Rewrite both files (all or none); unforced, at most once per
        min_interval_s (and never more often than 20x the time a write takes),
        so a batch of 100 000 rows does not spend its time rewriting them."""
        if not self._dirty:
            return
        now = time.monotonic()
        if not force and now - self._last < max(self.min_interval_s, 20 * self._cost):
            return
        t = time.perf_counter()
        write_outputs([(self.folder / JSONL, self.jsonl_text()),
                       (self.folder / CSV, self.csv_text())])
        self._cost = time.perf_counter() - t
        self._last = time.monotonic()
        self._dirty = False

    def jsonl_text(self) -> str:
        return "".join(json.dumps(self.records[r], ensure_ascii=False, sort_keys=False) + "\n"
                       for r in sorted(self.records))

    def csv_columns(self) -> list[str]:
        ours = ["row", "payload"]
        carried = [c if c not in _OURS else f"column:{c}" for c in self.carried]
        return (ours + carried + ["file", "sha256", "plate", "slot", "x_mm", "y_mm", "status",
                                  "readable"]
                + [f"check_{d}" for d in self.decoders]
                + ["contrast", "error", "worker"] + [f"{t}_s" for t in TIMES]
                + ["finished", "batch"])

    def csv_text(self) -> str:
        buf = io.StringIO(newline="")
        cols = self.csv_columns()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        for r in sorted(self.records):
            rec = self.records[r]
            flat = {k: rec.get(k, "") for k in ("row", "payload", "file", "sha256", "plate", "slot",
                                                "x_mm", "y_mm", "status", "readable", "contrast",
                                                "error", "worker", "finished", "batch")}
            flat = {k: "" if v is None else v for k, v in flat.items()}
            for c in self.carried:
                flat[c if c not in _OURS else f"column:{c}"] = rec.get("columns", {}).get(c, "")
            for d in self.decoders:
                flat[f"check_{d}"] = rec.get("decoders", {}).get(d, "")
            for t in TIMES:
                v = rec.get("seconds", {}).get(t)
                flat[f"{t}_s"] = "" if v is None else f"{v:.3f}"
            if isinstance(flat["readable"], bool):
                flat["readable"] = "yes" if flat["readable"] else "no"
            w.writerow([flat.get(c, "") for c in cols])
        return buf.getvalue()


_OURS = {"row", "payload", "file", "sha256", "plate", "slot", "x_mm", "y_mm", "status",
         "readable", "contrast", "error", "worker", "finished", "batch"} | {f"{t}_s" for t in TIMES}


def now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def folder_is_usable(folder: str) -> str | None:
    """Why `folder` cannot be the output folder (None: it can)."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        return "is a file, not a folder: give a folder for the batch's outputs"
    q = p
    while not q.exists():
        q = q.parent
    if not q.is_dir():
        return f"cannot be made: {q} is a file"
    if not os.access(q, os.W_OK | os.X_OK):
        return f"cannot write in {q}: permission denied"
    return None
