"""One slice for the OctoPrint plugin, in a process of its own.

``python -m qr3d_slice.octoprint.worker`` reads one request (JSON) on stdin
and answers in JSON lines on stdout: ``{"progress": f, "message": s}`` as
the pipeline goes, then ``{"done": {...}}`` or ``{"error": message}``.

A process, not a thread of OctoPrint's server: a cancel is a kill that
takes effect at once (the pipeline has no way to stop a stage midway), and
the slicer's CPU-bound work does not hold the server's interpreter lock.

The request:
``model``        the uploaded part (.json qr3d part, or .step/.stp);
``profile``      the OctoPrint profile data (profiles.py) and ``label``;
``options``      slicing options (options.py): until_readable, a bare STEP's code;
``machinecode``  where the G-code goes (written atomically);
``picture``      where the PNG of the code as its roads render it goes;
``require``      the check's verdict: "any" or "all" of its decoders must read.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from ..errors import QR3DError

# The pipeline's stages and the share of the work done when each reports
# (the wave: embedding ~10 %, slicing ~45 %, toolpaths and G-code ~35 %,
# the check ~10 % of the time).
STAGE_DONE = {"embed": 0.10, "slice": 0.55, "G-code": 0.88}
CHECKED = 0.97


class Reporter:
    def __init__(self, out):
        self._out = out
        self._at = 0.0

    def send(self, **msg) -> None:
        self._out.write(json.dumps(msg) + "\n")
        self._out.flush()

    def progress(self, fraction: float, message: str) -> None:
        self._at = max(self._at, fraction)       # never backwards
        self.send(progress=self._at, message=message)

    def stage(self, message: str) -> None:
        """The pipeline's progress strings ("embed: ...", "slice: ...")."""
        stage = message.split(":", 1)[0]
        done = STAGE_DONE.get(stage)
        if stage == "embed":                     # each offset round creeps on
            done = min(STAGE_DONE["embed"], self._at + 0.015)
        self.progress(self._at if done is None else done, message)


def load(request: dict):
    """The part as the request describes it, with the OctoPrint profile in
    place of the part's own ``profile`` (its ``overrides`` and the profile's
    sets still apply, in the command line's order)."""
    from ..jsonio import load_json_file
    from ..partfile import is_step_path, part_from_dict, step_document
    from ..pipeline import check_start_gcode
    from . import options as opts
    from .profiles import relabel, toml_file

    model = Path(request["model"])
    label = request["label"]
    data = request["profile"]
    qr = opts.step_qr(request["options"], file=model.name)
    with toml_file(data, label=label) as toml:
        try:
            if is_step_path(str(model)):
                doc = step_document(str(model), qr=qr, profile=str(toml))
            else:
                if qr is not None:
                    raise QR3DError(model.name, None, "the qr.* options apply to a bare STEP "
                                    "file; a part file says it in its own field qr")
                doc = load_json_file(model)
                if isinstance(doc, dict):
                    doc = dict(doc, profile=str(toml))
            part = part_from_dict(doc, file=model.name, base_dir=model.parent,
                                  sets=data.get("sets", []), path=model)
            check_start_gcode(part.profile)
            return part
        except QR3DError as e:
            raise relabel(e, toml, label) from None


def run(request: dict, report: Reporter) -> dict:
    from ..atomic import atomic_write
    from ..pipeline import slice_part
    from . import options as opts

    report.progress(0.01, "reading the part")
    part = load(request)
    res = slice_part(part, report.stage,
                     until_readable=opts.until_readable(request["options"]))
    atomic_write(request["machinecode"], res.gcode)
    check = code_check(res, request["picture"], request.get("require", "any"), report)
    report.progress(1.0, "done")
    return {"stats": _stats(res.stats), "check": check, "warnings": list(part.warnings),
            "profile": request["label"], "qr_data": None if res.part.qr is None else res.part.qr.data}


def code_check(res, picture: str, require: str, report: Reporter) -> dict:
    """`qr3d check --from-gcode`: the code rendered from the G-code's roads."""
    from ..atomic import atomic_write
    if res.part.qr is None:
        return {"has_code": False, "readable": None, "detectors": []}
    from ..batch.work import check_gcode
    from ..check.camera import png_bytes
    report.progress(STAGE_DONE["G-code"], "check: rendering the code from the G-code's roads")
    c = check_gcode(res.part, res.gcode, require=require)
    atomic_write(picture, png_bytes(c.rendering))
    verdict = "reads" if c.readable else "does NOT read"
    report.progress(CHECKED, f"check: the code {verdict}")
    return {"has_code": True, "readable": bool(c.readable), "require": require,
            "detectors": [d.line() for d in c.results]}


def _stats(s) -> dict:
    return {"layer_count": s.layer_count, "raft_layers": s.raft_layers, "time_s": s.time_s,
            "filament_mm": s.filament_mm, "filament_g": s.filament_g,
            "bounds": list(s.bounds)}


def main() -> int:
    # JSON lines on the real stdout only: anything else printed (a library's
    # chatter) goes to stderr, which the plugin logs
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    report = Reporter(out)
    try:
        request = json.load(sys.stdin)
        report.send(done=run(request, report))
    except QR3DError as e:
        report.send(error=str(e))
    except Exception as e:           # printer.JobError: the finished G-code breaks a limit
        import printer
        if isinstance(e, (printer.JobError, printer.PortError)):
            report.send(error=str(e))
            return 0
        raise                        # a bug: the traceback goes to stderr, the plugin logs it
    return 0


if __name__ == "__main__":
    sys.exit(main())
