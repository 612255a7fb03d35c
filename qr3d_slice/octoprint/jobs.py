"""The running slices: each a worker process (worker.py), tracked by the
path its G-code goes to, as OctoPrint's cancel_slicing names a job."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

KILL_AFTER_S = 5.0      # a worker that ignores SIGTERM this long is killed


class Cancelled(Exception):
    pass


class Failed(Exception):
    """The slice failed; str() is the message for the user."""


@dataclass
class _Job:
    model: str = ""
    proc: subprocess.Popen | None = None
    cancelled: bool = False
    stderr: list[str] = field(default_factory=list)


class SliceJobs:
    def __init__(self, logger: logging.Logger | None = None):
        self._log = logger or logging.getLogger(__name__)
        self._lock = threading.Lock()
        self._jobs: dict[str, _Job] = {}

    def running(self) -> list[str]:
        with self._lock:
            return list(self._jobs)

    def running_models(self) -> dict[str, str]:
        """machinecode path -> the model it is sliced from."""
        with self._lock:
            return {k: j.model for k, j in self._jobs.items()}

    def run(self, request: dict, on_progress: Callable[[float, str], None]) -> dict:
        """Slice as the request says (worker.py); the worker's result.
        Cancelled when cancel() stopped it, Failed with qr3d's message."""
        key = request["machinecode"]
        job = _Job(model=request["model"])
        with self._lock:
            if key in self._jobs:
                raise Failed(f"a slice to {key} is running already")
            self._jobs[key] = job
            job.proc = subprocess.Popen(
                [sys.executable, "-m", "qr3d_slice.octoprint.worker"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True, encoding="utf-8")
        try:
            return self._follow(job, request, on_progress)
        finally:
            with self._lock:
                del self._jobs[key]
            if job.cancelled:
                _remove_staged(key)

    def _follow(self, job: _Job, request: dict, on_progress) -> dict:
        proc = job.proc
        drain = threading.Thread(target=self._drain, args=(job,), daemon=True)
        drain.start()
        try:
            proc.stdin.write(json.dumps(request))
            proc.stdin.close()
        except BrokenPipeError:
            pass                                  # killed before it read: see below
        result = error = None
        for line in proc.stdout:
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                self._log.warning("qr3d worker: %s", line.rstrip())
                continue
            if "progress" in msg and not job.cancelled:
                on_progress(float(msg["progress"]), str(msg.get("message", "")))
            elif "done" in msg:
                result = msg["done"]
            elif "error" in msg:
                error = msg["error"]
        rc = proc.wait()
        drain.join(timeout=KILL_AFTER_S)
        if job.cancelled:
            raise Cancelled()
        if error is not None:
            raise Failed(error)
        if result is None:
            last = next((s for s in reversed(job.stderr) if s.strip()), "no message")
            raise Failed(f"the qr3d slicer stopped (exit status {rc}): {last.strip()}")
        return result

    def _drain(self, job: _Job) -> None:
        for line in job.proc.stderr:
            job.stderr.append(line)
            self._log.info("qr3d worker: %s", line.rstrip())

    def cancel(self, machinecode_path: str) -> bool:
        """Stop the slice to that path (False: none is running)."""
        with self._lock:
            job = self._jobs.get(machinecode_path)
            if job is None or job.proc is None:
                return False
            job.cancelled = True
            proc = job.proc
        if proc.poll() is None:
            proc.terminate()
            timer = threading.Timer(KILL_AFTER_S, lambda: proc.poll() is None and proc.kill())
            timer.daemon = True
            timer.start()
        return True


def _remove_staged(path: str) -> None:
    """A killed worker may leave atomic_write's staged file beside the
    destination (``.<name>.*.tmp``, qr3d_slice/atomic.py): remove it."""
    p = Path(path)
    try:
        for f in p.parent.glob(f".{p.name}.*.tmp"):
            os.unlink(f)
    except OSError:
        pass
