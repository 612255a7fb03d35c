"""What the panel shows and the print flag reads, kept in the plugin's data
folder (so it outlives a restart): the last slice (its state, progress,
the check's verdict) with the picture of its code, and the verdict of
every G-code file qr3d sliced, by its path in OctoPrint's storage."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

from ..atomic import atomic_write

LAST = "last.json"
PICTURE = "last.png"
VERDICTS = "gcode.json"


class Records:
    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self._lock = threading.Lock()
        self.last = self._read(LAST, None)
        self.verdicts: dict[str, dict] = self._read(VERDICTS, {})
        self._pending: dict[str, dict] = {}      # model path -> finished slice, until OctoPrint stores it

    def _read(self, name: str, default):
        try:
            return json.loads((self.folder / name).read_text())
        except (OSError, ValueError):
            return default

    def _write(self, name: str, value) -> None:
        atomic_write(self.folder / name, json.dumps(value, indent=1))

    def picture_path(self) -> Path:
        return self.folder / PICTURE

    def pending_picture(self, machinecode_path: str) -> str:
        """Where a running slice puts its picture until it is the last one."""
        return str(self.folder / f"pending-{Path(machinecode_path).name}.png")

    def started(self, model: str, profile: str) -> dict:
        with self._lock:
            seq = (self.last or {}).get("seq", 0) + 1
            self.last = {"seq": seq, "model": model, "profile": profile, "state": "slicing",
                         "progress": 0.0, "message": "", "started": time.time(),
                         "gcode": None, "result": None, "error": None, "picture": False}
            self._write(LAST, self.last)
            return dict(self.last)

    def progress(self, seq: int, fraction: float, message: str) -> dict | None:
        """The new state if seq is still the last slice (not saved: it changes often)."""
        with self._lock:
            if not self.last or self.last["seq"] != seq:
                return None
            self.last.update(progress=fraction, message=message)
            return dict(self.last)

    def finished(self, seq: int, state: str, *, result: dict | None = None,
                 error: str | None = None, picture: str | None = None,
                 model_path: str | None = None) -> dict | None:
        with self._lock:
            if picture and os.path.exists(picture):
                if state == "done" and self.last and self.last["seq"] == seq:
                    os.replace(picture, self.picture_path())
                else:
                    os.unlink(picture)           # failed, cancelled, or a later slice owns the panel
            if state == "done" and model_path:
                self._pending[model_path] = {"seq": seq, "result": result}
            if not self.last or self.last["seq"] != seq:
                return None
            self.last.update(state=state, result=result, error=error,
                             picture=bool(picture) and state == "done",
                             progress=1.0 if state == "done" else self.last["progress"])
            self._write(LAST, self.last)
            return dict(self.last)

    def stored(self, model_path: str, gcode: str) -> dict | None:
        """OctoPrint stored the G-code of the model's slice as `gcode`: its verdict
        is kept under that name (for the print flag)."""
        with self._lock:
            done = self._pending.pop(model_path, None)
            if done is None:
                return None
            check = (done["result"] or {}).get("check", {})
            self.verdicts[gcode] = {"model": os.path.basename(model_path),
                                    "has_code": check.get("has_code", False),
                                    "readable": check.get("readable"),
                                    "detectors": check.get("detectors", [])}
            self._write(VERDICTS, self.verdicts)
            if self.last and self.last["seq"] == done["seq"]:
                self.last["gcode"] = gcode
                self._write(LAST, self.last)
            return dict(self.last) if self.last else None

    def forget(self, gcode: str) -> None:
        """The G-code file was deleted or replaced by something qr3d did not slice."""
        with self._lock:
            if self.verdicts.pop(gcode, None) is not None:
                self._write(VERDICTS, self.verdicts)
