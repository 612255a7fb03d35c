"""One code of a batch: the part with the row's payload, embedded, sliced
and checked from its own G-code.  This runs on the workers.

A worker gets the part as a `PartSource` (the part document, the files it
names, the --set list: small and picklable, so a worker on another machine
needs nothing but qr3d installed) and builds the `Part` from it once per
process (`base_part`): the reading and the geometric checks are done once
per worker, not once per code, and its codes share one `Memo`
(`batch_memo`: what the grooves cannot reach, see docs/batch.md).  A row's part is that part with `qr.data`
replaced and the symbol version it resolves to (`part_with_payload`), which
is what a part file with that `qr.data` would read as.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
import socket
import tempfile
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import QR3DError

STATUS_OK, STATUS_UNREADABLE, STATUS_FAILED = "ok", "unreadable", "failed"


@dataclass(frozen=True)
class PartSource:
    """What a worker needs to build the batch's part."""
    doc: dict                          # the part document (qr3d-part/1)
    file: str                          # its name, for messages
    base_dir: str | None               # where its relative references point (on the client)
    sets: tuple[str, ...] = ()
    files: dict = field(default_factory=dict)   # reference in doc -> bytes (STEP, profile)
    version: int | None = None         # --version: the QR version every code uses

    @property
    def token(self) -> str:
        h = hashlib.sha256(pickle.dumps((self.doc, self.file, self.sets, self.version,
                                         sorted(self.files.items())), protocol=4))
        return h.hexdigest()


def source_of(doc: dict, *, file: str, base_dir: Path | None, sets, version=None) -> PartSource:
    """A PartSource carrying the files the document names (its STEP file, a
    profile given as a path), so that workers elsewhere can read it."""
    files = {}
    base = Path(base_dir) if base_dir else Path.cwd()
    for key in ("step", "profile"):
        ref = doc.get(key)
        if isinstance(ref, str) and ref:
            p = Path(ref) if Path(ref).is_absolute() else base / ref
            if p.is_file():
                files[ref] = p.read_bytes()
    return PartSource(doc, file, None if base_dir is None else str(base_dir), tuple(sets or ()),
                      files, version)


_cache: dict[str, tuple] = {}
_lock = threading.Lock()


def base_part(src: PartSource):
    """The part, read and checked once per process."""
    return _base(src)[0]


def batch_memo(src: PartSource):
    """What this process's codes of the batch share (qr3d_slice.memo.Memo):
    the code's placement, the patches and layers the grooves do not reach."""
    return _base(src)[1]


def _base(src: PartSource) -> tuple:
    from ..memo import Memo
    with _lock:
        got = _cache.get(src.token)
        if got is None:
            got = (_build(src), Memo())
            _cache.clear()                 # one batch at a time per worker
            _cache[src.token] = got
        return got


def _build(src: PartSource):
    from ..partfile import part_from_dict
    doc, base = dict(src.doc), src.base_dir
    if src.files:
        # the files go into a folder of this process, under their own names
        tmp = Path(tempfile.mkdtemp(prefix="qr3d-batch-"))
        for ref, data in src.files.items():
            (tmp / Path(ref).name).write_bytes(data)
            for key in ("step", "profile"):
                if doc.get(key) == ref:
                    doc[key] = Path(ref).name
        base = str(tmp)
    return part_from_dict(doc, file=src.file, base_dir=Path(base) if base else None,
                          sets=list(src.sets), path=None if src.file == "-" else Path(src.file))


def part_with_payload(part, payload: str, version: int | None = None):
    """The part whose code says `payload`: qr.data replaced and the symbol
    version re-resolved (qr.version, or `version`, else the smallest that
    holds it), as partfile._read_qr resolves it."""
    from ..qrcode import qr_version
    q = part.qr
    if q is None:
        raise QR3DError(part.file, "qr", "the part has no QR code: a batch gives each part its own")
    v = version if version is not None else q.version
    try:
        sv = qr_version(payload, q.ecc, v)
    except QR3DError as e:
        raise e.located(part.file) from None
    return dataclasses.replace(part, qr=dataclasses.replace(
        q, data=payload, version=v, symbol_version=sv, embedded=None))


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_code(src: PartSource, row: int, payload: str, *, until_readable: bool = False,
             require: str = "any", png: bool = False, plan: bool = False) -> dict:
    """Embed, slice and check one payload.  Never raises for a bad row: the
    result says what failed (a dead worker is the engine's business: the
    task is run again elsewhere).  ``plan``: also hand back the toolpaths
    (for a plate) and the code's square on the part."""
    t0 = time.perf_counter()
    out = {"row": row, "payload": payload, "worker": worker_name(), "status": STATUS_FAILED,
           "error": "", "gcode_z": None, "png": None, "decoders": {}, "seconds": {}}
    from ..parallel import set_jobs
    set_jobs(1)        # one code per worker, a worker per core: no pools within
    try:
        part = base_part(src)
        out["seconds"]["read"] = time.perf_counter() - t0
        mine = part_with_payload(part, payload, src.version)
        from ..pipeline import slice_part
        res = slice_part(mine, until_readable=until_readable, memo=batch_memo(src))
        out["seconds"].update(res.seconds)
        t1 = time.perf_counter()
        check = check_gcode(res.part, res.gcode, require=require)
        out["seconds"]["check"] = time.perf_counter() - t1
        out["decoders"] = {d.name: _verdict(d) for d in check.results}
        out["readable"] = bool(check.readable)
        out["contrast"] = round(float(check.stats["contrast"]), 4)
        out["status"] = STATUS_OK if check.readable else STATUS_UNREADABLE
        out["gcode_z"] = zlib.compress(res.gcode.encode("utf-8"), 3)
        out["gcode_sha256"] = hashlib.sha256(res.gcode.encode("utf-8")).hexdigest()
        if png:
            from ..check.camera import png_bytes
            out["png"] = png_bytes(check.rendering)
        if plan:
            from ..slicer.toolpaths import code_square
            out["plan_z"] = zlib.compress(pickle.dumps(res.plan, protocol=5), 1)
            out["placement"] = (res.placement.dx, res.placement.dy, res.placement.dz)
            sq = code_square(res.part)
            out["code_square"] = None if sq is None else [list(c) for c in sq.exterior.coords]
    except QR3DError as e:
        out["error"] = str(e)
    except Exception as e:          # a bug on one row must not sink the batch: say it
        out["error"] = f"internal error: {type(e).__name__}: {e}"
    out["seconds"]["total"] = time.perf_counter() - t0
    return out


def _verdict(d) -> str:
    if d.ok:
        return "read"
    if d.text is not None:
        return f"misread {d.text!r}"
    return d.note or "not decoded"


def check_gcode(part, gcode: str, *, require: str = "any"):
    """`qr3d check --from-gcode`: the code rendered from the G-code's own
    roads (what the printer lays down), decoded against the part's data."""
    from ..check.decode import check_scene
    from ..check.embedded import scene_of_embedded
    from ..check.scene import scene_from_gcode
    from ..roads import read_roads
    scene = scene_from_gcode(scene_of_embedded(part), read_roads(gcode))
    return check_scene(scene, require=require)
