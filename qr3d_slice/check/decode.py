"""Decode a rendering with OpenCV's QR detectors, and the verdict.

Detectors (`detectors()`), each tried on the grey picture and, if that fails,
on a 2x bicubic enlargement of it (as a scanner zooms in):

* ``QRCodeDetector``: cv2.QRCodeDetector, OpenCV's classic detector;
* ``QRCodeDetectorAruco``: cv2.QRCodeDetectorAruco (finder patterns found
  with the ArUco contour machinery);
* ``WeChatQRCode``: cv2.wechat_qrcode_WeChatQRCode from opencv-contrib.
  Without model files it runs its traditional (ZXing-derived) detector,
  which is what the wheel gives: the CNN detector and super-resolution
  models (detect.prototxt, detect.caffemodel, sr.prototxt, sr.caffemodel)
  are NOT shipped in the wheel.  Put them in a folder named by
  QR3D_WECHAT_MODELS to use them; without it the detector still runs.
  It is left out only if opencv-contrib is not installed.

The verdict (`CheckResult.readable`): the code reads when AT LEAST ONE
available detector returns exactly the expected data (``require="any"``, the
default: a phone's scanner is one decoder, and the ZXing-derived WeChat
detector is the one closest to those; the classic and ArUco detectors fail
on ambient-occlusion pictures that the others read, and on tilts of a few
degrees).  ``require="all"`` asks every available detector to read it.  A
detector that reads *other* text counts as a failure ("misread").
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

WECHAT_MODEL_FILES = ("detect.prototxt", "detect.caffemodel", "sr.prototxt", "sr.caffemodel")


def _wechat():
    import cv2
    if not hasattr(cv2, "wechat_qrcode_WeChatQRCode"):
        return None
    folder = os.environ.get("QR3D_WECHAT_MODELS")
    if folder:
        files = [os.path.join(folder, f) for f in WECHAT_MODEL_FILES]
        if all(os.path.isfile(f) for f in files):
            return cv2.wechat_qrcode_WeChatQRCode(*files)
    return cv2.wechat_qrcode_WeChatQRCode()


def detectors() -> dict:
    """name -> function(gray uint8) -> list of decoded strings."""
    import cv2
    out = {}

    def classic(make):
        def run(img):
            det = make()
            text, _, _ = det.detectAndDecode(img)
            return [text] if text else []
        return run

    out["QRCodeDetector"] = classic(cv2.QRCodeDetector)
    if hasattr(cv2, "QRCodeDetectorAruco"):
        out["QRCodeDetectorAruco"] = classic(cv2.QRCodeDetectorAruco)
    if hasattr(cv2, "wechat_qrcode_WeChatQRCode"):
        def wechat(img):
            det = _wechat()
            texts, _ = det.detectAndDecode(img)
            return [t for t in texts if t]
        out["WeChatQRCode"] = wechat
    return out


def wechat_uses_models() -> bool:
    folder = os.environ.get("QR3D_WECHAT_MODELS")
    return bool(folder) and all(os.path.isfile(os.path.join(folder, f)) for f in WECHAT_MODEL_FILES)


@dataclass
class DetectorResult:
    name: str
    text: str | None           # what it read (None: nothing)
    ok: bool                   # read exactly the expected data
    note: str = ""             # "", "misread", "not detected", an error

    def line(self) -> str:
        if self.ok:
            return f"{self.name}: read {self.text!r}"
        if self.text is not None:
            return f"{self.name}: FAILED: misread {self.text!r}"
        return f"{self.name}: FAILED: {self.note or 'not decoded'}"


def decode(gray_u8: np.ndarray, expected: str) -> list[DetectorResult]:
    import cv2
    img = np.ascontiguousarray(gray_u8, dtype=np.uint8)
    big = None
    results = []
    for name, run in detectors().items():
        got: list[str] = []
        note = ""
        for attempt in ("as is", "2x"):
            if attempt == "2x":
                if big is None:
                    big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
                src = big
            else:
                src = img
            try:
                got = run(src)
            except cv2.error as e:          # a detector's internal failure is a failure to read
                note = f"OpenCV error: {str(e).strip().splitlines()[-1][:120]}"
                got = []
            if expected in got:
                break
        if expected in got:
            results.append(DetectorResult(name, expected, True))
        elif got:
            results.append(DetectorResult(name, got[0], False, "misread"))
        else:
            results.append(DetectorResult(name, None, False, note or "not decoded"))
    return results


def verdict(results: list[DetectorResult], require: str = "any") -> bool:
    if not results:
        return False
    if require == "all":
        return all(r.ok for r in results)
    return any(r.ok for r in results)


@dataclass
class CheckResult:
    results: list[DetectorResult]
    readable: bool
    stats: dict                        # camera.module_stats
    rendering: object                  # camera.Rendering
    require: str = "any"
    sweep: dict | None = None          # see sweep_tilt
    extra: dict = field(default_factory=dict)


def check_scene(scene, *, require: str = "any", **render_kwargs) -> CheckResult:
    """Render the scene and decode it."""
    from .camera import module_stats, render
    r = render(scene, **render_kwargs)
    res = decode(r.gray_u8, scene.data)
    return CheckResult(res, verdict(res, require), module_stats(scene.grid, r.module_mean), r,
                       require)


SWEEP_STEP_DEG = 2.5
SWEEP_MAX_DEG = 40.0


def sweep_tilt(scene, *, step: float = SWEEP_STEP_DEG, max_deg: float = SWEEP_MAX_DEG,
               **render_kwargs) -> dict:
    """The largest view tilt, in steps from 0, up to which the code reads.

    Per detector: the largest angle of an unbroken run of reads from 0
    (None: not even head-on).  "all": the largest angle up to which every
    detector reads; "any": up to which at least one does.  Stops once no
    detector reads.
    """
    angles = np.arange(0.0, max_deg + 1e-9, step)
    names = list(detectors())
    best = {n: None for n in names}
    alive = set(names)
    all_best = any_best = None
    all_alive = any_alive = True
    for a in angles:
        r = check_scene(scene, tilt_deg=float(a), **render_kwargs)
        ok = {d.name: d.ok for d in r.results}
        for n in list(alive):
            if ok.get(n):
                best[n] = float(a)
            else:
                alive.discard(n)
        if all_alive and all(ok.values()):
            all_best = float(a)
        else:
            all_alive = False
        if any_alive and any(ok.values()):
            any_best = float(a)
        else:
            any_alive = False
        if not any_alive:
            break
    return {"per_detector": best, "all": all_best, "any": any_best, "step": step,
            "max": max_deg}


def embedding_reads(emb, *, require: str = "any", **render_kwargs) -> bool:
    """Does the code of an Embedding read when rendered?  The acceptance
    test of ``--until-readable`` (embed.groove takes it)."""
    from .embedded import scene_from_embedding
    part = emb.part
    scene = scene_from_embedding(emb, part.qr.data, name=part.name)
    return check_scene(scene, require=require, **render_kwargs).readable
