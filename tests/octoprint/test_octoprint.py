"""qr3d inside a real OctoPrint: profiles, slicing through the REST API with
OctoPrint's progress reporting, the G-code read back, a print on the
virtual printer to the end, cancellation, clear errors, and the panel in a
headless browser.  One server for the module (conftest.py); the puck is
sliced to the end once, the wave is cancelled midway.

The puck's G-code (~167k lines) would take the virtual printer minutes to
stream; the print to the end uses the small part of
support.batch_parts, sliced with coarse overrides (which tests that they
take effect)."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from pathlib import Path

import pytest

from support.gcode_parser import parse_gcode
from support.batch_parts import small_doc
from support.parts import EXAMPLES, tag_doc

DONE = ("SlicingDone", "SlicingFailed", "SlicingCancelled")
# coarse settings for the small part that is printed to the end, as `--set` would give them
TAG_OVERRIDES = {"process.layer_height_mm": 0.29, "process.first_layer_height_mm": 0.29,
                 "process.infill_density": 0.1, "process.raft": False,
                 "process.top_layers": 2, "process.bottom_layers": 2, "process.perimeters": 1,
                 "process.road_width_mm": 1.2}


def upload(op, name: str, text: str) -> None:
    r = op.post("/api/files/local", files={"file": (name, text, "application/octet-stream")})
    assert r.status_code == 201, r.text


def slice_request(op, model: str, gcode: str, **extra):
    body = {"command": "slice", "slicer": "qr3d", "gcode": gcode, **extra}
    return op.post(f"/api/files/local/{model}", json=body)


def download(op, name: str) -> str:
    r = op.get(f"/downloads/files/local/{name}")
    assert r.status_code == 200
    return r.text


def files(op) -> set[str]:
    return {f["path"] for f in op.get("/api/files/local?recursive=true").json()["files"]}


def progress_of(op, since: int, model: str) -> list[int]:
    return [m["slicingProgress"]["progress"] for m in op.messages_since(since)
            if "slicingProgress" in m and m["slicingProgress"]["source_path"] == model]


@pytest.fixture(scope="module")
def puck(octoprint):
    """The puck, uploaded and sliced with qr3d once through the REST API."""
    op = octoprint
    # preheat as a user would: the print test's M190/M109 then find the heaters hot
    op.post("/api/printer/command", json={"commands": ["M140 S80", "M104 S275"]})
    upload(op, "puck.json", (EXAMPLES / "puck.json").read_text())
    since = op.mark()
    t = time.monotonic()
    # 0.19 mm layers (a height the profile offers; the code still reads): the
    # plugin's behaviour does not depend on the layer count, the suite's time does
    r = slice_request(op, "puck.json", "puck.gcode", profile="zortrax-m200-abs",
                      **{"profile.process.layer_height_mm": 0.19})
    assert r.status_code == 202, r.text
    event = op.wait_event(DONE, since=since, timeout=240, where=lambda p: p["stl"] == "puck.json")
    print(f"puck: sliced in {time.monotonic() - t:.0f} s")
    return {"event": event, "seconds": time.monotonic() - t, "since": since,
            "gcode": download(op, "puck.gcode") if event["type"] == "SlicingDone" else ""}


def test_slicer_and_bundled_profiles_are_registered(octoprint):
    from qr3d_slice.profile import list_profiles
    slicers = octoprint.get("/api/slicing").json()
    qr3d = slicers["qr3d"]
    assert qr3d["configured"] and qr3d["displayName"] == "qr3d"
    assert {"json", "step", "stp"} <= set(qr3d["extensions"]["source"])
    assert set(list_profiles()) <= set(qr3d["profiles"])
    assert qr3d["profiles"]["zortrax-m200-abs"]["default"]


def test_profile_view_is_the_toml_profile(octoprint):
    from qr3d_slice.profile import load_profile
    r = octoprint.get("/api/slicing/qr3d/profiles/zortrax-m200-abs")
    assert r.status_code == 200
    data = r.json()["data"]
    assert {k: data[k] for k in ("name", "description", "printer", "material", "process")} \
        == load_profile("zortrax-m200-abs").to_dict()
    assert data["sets"] == []


def test_profile_import_edit_and_clear_errors(octoprint):
    from qr3d_slice.profile import load_profile
    op = octoprint
    text = load_profile("zortrax-m200-abs").to_toml().replace(
        'name = "zortrax-m200-abs"', 'name = "m200-fine"').replace(
        "layer_height_mm = 0.14", "layer_height_mm = 0.09")
    r = op.put("/api/slicing/qr3d/profiles/m200-fine", json={"data": {"toml": text},
                                                            "displayName": "M200 fine"})
    assert r.status_code == 201, r.text
    data = op.get("/api/slicing/qr3d/profiles/m200-fine").json()["data"]
    assert data["name"] == "m200-fine" and data["process"]["layer_height_mm"] == 0.09

    # an edit is a --set on top of the profile, checked as the command line checks it
    r = op.patch("/api/slicing/qr3d/profiles/m200-fine",
                 json={"data": {"process.perimeters": 3}})
    assert r.status_code == 200, r.text
    assert op.get("/api/slicing/qr3d/profiles/m200-fine").json()["data"]["sets"] \
        == ["process.perimeters=3"]
    r = op.patch("/api/slicing/qr3d/profiles/m200-fine",
                 json={"data": {"printer.max_nozzle_c": 400}})
    assert r.status_code == 400
    assert "may lower the printer's limits but not raise them" in r.text
    r = op.patch("/api/slicing/qr3d/profiles/m200-fine", json={"data": {"process.layer_heigth_mm": 1}})
    assert r.status_code == 400 and "did you mean 'layer_height_mm'" in r.text

    bad = text.replace("perimeters = 2", "perimeters = 2.5")
    r = op.put("/api/slicing/qr3d/profiles/broken", json={"data": {"toml": bad}})
    assert r.status_code == 400 and "process.perimeters: must be an integer, not 2.5" in r.text
    assert "broken" not in op.get("/api/slicing/qr3d/profiles").json()


def test_puck_slices_in_the_background_with_progress(octoprint, puck):
    from qr3d_slice.batch.work import check_gcode
    from qr3d_slice.partfile import read_part
    from qr3d_slice.pipeline import embedded
    assert puck["event"]["type"] == "SlicingDone", puck["event"]
    progress = progress_of(octoprint, puck["since"], "puck.json")
    assert len(set(progress)) >= 6 and progress == sorted(progress) and progress[-1] == 100

    prog = parse_gcode(puck["gcode"])
    layers = puck["gcode"].count(";LAYER:")
    assert layers == len(prog.layers) > 70          # 15 mm in 0.19 mm layers, and the raft
    assert len(prog.segments) > 10_000

    # the code as the G-code's own roads render it reads
    part = embedded(read_part(EXAMPLES / "puck.json", sets=["process.layer_height_mm=0.19"]))
    check = check_gcode(part, puck["gcode"])
    assert check.readable, [d.line() for d in check.results]

    # OctoPrint stored qr3d's analysis with the file
    meta = octoprint.get("/api/files/local/puck.gcode").json()
    a = meta["gcodeAnalysis"]
    header_s = float(re.search(r"^;TIME:(\d+)$", puck["gcode"], re.M).group(1))   # the writer's estimate
    assert a["estimatedPrintTime"] == pytest.approx(header_s, abs=1) and header_s > 30 * 60
    assert a["filament"]["tool0"]["length"] == pytest.approx(prog.filament_mm, rel=0.02)
    assert a["filament"]["tool0"]["volume"] == pytest.approx(
        3.14159265 * 0.875 ** 2 * prog.filament_mm / 1000, rel=0.02)
    assert [ln["name"] for ln in meta["links"] if ln["rel"] == "model"] == ["puck.json"]

    # the panel's record and picture
    state = octoprint.get("/api/plugin/qr3d").json()
    last = state["last"]
    assert last["state"] == "done" and last["gcode"] == "puck.gcode"
    assert last["result"]["check"]["readable"] is True
    assert last["result"]["stats"]["layer_count"] == layers
    assert state["verdicts"]["puck.gcode"]["readable"] is True
    png = octoprint.get("/plugin/qr3d/picture.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_overrides_take_effect_and_the_part_prints_to_the_end(octoprint, puck):
    op = octoprint
    upload(op, "small.json", json.dumps(small_doc()))
    since = op.mark()
    t = time.monotonic()
    overrides = {f"profile.{k}": v for k, v in TAG_OVERRIDES.items()}
    r = slice_request(op, "small.json", "small.gcode", profile="zortrax-m200-abs", **overrides)
    assert r.status_code == 202, r.text
    ev = op.wait_event(DONE, since=since, timeout=120, where=lambda p: p["stl"] == "small.json")
    assert ev["type"] == "SlicingDone", ev
    text = download(op, "small.gcode")
    prog = parse_gcode(text)
    z = prog.layer_z()
    heights = [round(b - a, 3) for a, b in zip(list(z.values()), list(z.values())[1:])]
    # layer_height_mm; the top's 0.43 mm remainder split over the last two (the dome at 4.78 mm)
    assert set(heights[:-2]) == {0.29} and heights[-2] == heights[-1] < 0.29
    assert len(z) == 17
    assert min(z.values()) == pytest.approx(0.29)                   # first_layer_height_mm, raft=false
    assert not prog.by_type("RAFT") and ";TYPE:RAFT" not in text

    from qr3d_slice.batch.work import check_gcode
    from qr3d_slice.partfile import part_from_dict
    from qr3d_slice.pipeline import embedded
    part = embedded(part_from_dict(small_doc(), file="small.json",
                                   sets=[f"{k}={str(v).lower()}" for k, v in TAG_OVERRIDES.items()]))
    assert check_gcode(part, text).readable

    # print it on the virtual printer through OctoPrint's serial layer, to the end
    since = op.mark()
    t_print = time.monotonic()
    # the virtual printer sleeps a tenth of each move's time: at 10x feedrate
    # (M220, the printer's own multiplier; the G-code is unchanged) the job
    # takes as long as OctoPrint needs to stream its lines
    op.post("/api/printer/command", json={"commands": ["M220 S1000"]})
    r = op.post("/api/files/local/small.gcode", json={"command": "select", "print": True})
    assert r.status_code == 204, r.text
    done = op.wait_event(("PrintDone", "PrintFailed", "PrintCancelled"), since=since, timeout=150)
    assert done["type"] == "PrintDone", done
    print(f"small part: sliced and printed in {time.monotonic() - t:.0f} s "
          f"({time.monotonic() - t_print:.0f} s printing, {len(text.splitlines())} lines)")
    job = op.get("/api/job").json()
    assert job["job"]["file"]["path"] == "small.gcode"
    assert job["progress"]["completion"] == 100.0
    assert job["progress"]["filepos"] == job["job"]["file"]["size"]
    deadline = time.monotonic() + 30                # "Finishing" until the last ok
    while op.get("/api/printer").json()["state"]["text"] != "Operational":
        assert time.monotonic() < deadline, "the printer did not return to Operational"
        time.sleep(0.5)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


@pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER),
                    reason="needs chromium and chromedriver (apt-get install chromium chromium-driver)")
def test_the_panel_shows_the_code_and_its_verdict(octoprint, puck):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as EC
    from selenium.webdriver.support.ui import WebDriverWait
    op = octoprint
    assert op.get("/api/plugin/qr3d").json()["last"]["gcode"] == "small.gcode"   # the last slice

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,1000"):
        opts.add_argument(a)
    from selenium.webdriver.chrome.service import Service
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    try:
        driver.get(op.url + "/")
        wait = WebDriverWait(driver, 60)
        tab = wait.until(EC.element_to_be_clickable((By.CSS_SELECTOR, 'a[href="#tab_plugin_qr3d"]')))
        tab.click()
        img = wait.until(EC.visibility_of_element_located((By.ID, "qr3d_picture")))
        wait.until(lambda d: d.execute_script(
            "return arguments[0].complete && arguments[0].naturalWidth > 0", img))
        assert "plugin/qr3d/picture.png" in img.get_attribute("src")
        verdict = driver.find_element(By.CSS_SELECTOR, "#qr3d_panel .qr3d-verdict")
        assert "The code reads" in verdict.text
        assert "alert-success" in verdict.get_attribute("class")
        assert "small.json" in driver.find_element(By.ID, "qr3d_panel").text
    finally:
        driver.quit()


def _running_workers() -> list[str]:
    out = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"qr3d_slice.octoprint.worker" in cmd:
                out.append(pid)
    return out


def _midway(op, since: int, model: str) -> None:
    """Wait until the slice of model is past the embedding (>= 10 %)."""
    op.wait_for(lambda m: "slicingProgress" in m and m["slicingProgress"]["source_path"] == model
                and m["slicingProgress"]["progress"] >= 10, since=since, timeout=120)


def test_cancel_midway_leaves_no_gcode(octoprint, puck):
    op = octoprint
    upload(op, "wave.json", (EXAMPLES / "wave.json").read_text())    # the longest slice
    since = op.mark()
    r = slice_request(op, "wave.json", "wave-cancel.gcode")
    assert r.status_code == 202
    _midway(op, since, "wave.json")
    r = op.post("/api/plugin/qr3d", json={"command": "cancel", "model": "wave.json"})
    assert r.status_code == 200 and r.json()["cancelled"] == 1
    ev = op.wait_event(DONE, since=since, timeout=30,
                       where=lambda p: p.get("gcode") == "wave-cancel.gcode")
    assert ev["type"] == "SlicingCancelled", ev
    assert max(progress_of(op, since, "wave.json")) < 100
    assert "wave-cancel.gcode" not in files(op)
    assert not (op.uploads / "wave-cancel.gcode").exists()
    assert not list((op.base / "tmp").glob("*.gco*"))            # no staged or temporary G-code
    assert op.get("/api/plugin/qr3d").json()["last"]["state"] == "cancelled"
    deadline = time.monotonic() + 10
    while _running_workers() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _running_workers()


def test_slicing_again_to_the_same_file_cancels_the_first(octoprint):
    """OctoPrint's own cancel: a new slice to the destination of a running one
    calls cancel_slicing on it."""
    op = octoprint
    upload(op, "tag.json", json.dumps(tag_doc()))
    since = op.mark()
    assert slice_request(op, "tag.json", "same.gcode").status_code == 202     # 0.14 mm layers
    _midway(op, since, "tag.json")
    second = op.mark()
    overrides = {f"profile.{k}": v for k, v in TAG_OVERRIDES.items()}
    assert slice_request(op, "tag.json", "same.gcode", **overrides).status_code == 202
    first = op.wait_event(DONE, since=since, timeout=30)
    assert first["type"] == "SlicingCancelled", first
    done = op.wait_event(("SlicingDone", "SlicingFailed"), since=second, timeout=120)
    assert done["type"] == "SlicingDone", done
    ends = [m["event"]["type"] for m in op.messages_since(since)
            if "event" in m and m["event"]["type"] in DONE]
    assert ends == ["SlicingCancelled", "SlicingDone"]
    assert parse_gcode(download(op, "same.gcode")).layers == list(range(22))   # the second's


def test_bad_input_fails_with_qr3ds_message(octoprint):
    op = octoprint
    doc = tag_doc()
    doc["surfaces"]["top"]["knots_u"][5] = 0.1          # no longer non-decreasing
    upload(op, "bad.json", json.dumps(doc))
    since = op.mark()
    assert slice_request(op, "bad.json", "bad.gcode").status_code == 202
    ev = op.wait_event(DONE, since=since, timeout=60, where=lambda p: p["stl"] == "bad.json")
    assert ev["type"] == "SlicingFailed"
    assert ev["payload"]["reason"].startswith("bad.json: surfaces.top.knots_u[5]: knots must be "
                                              "non-decreasing")
    assert "Traceback" not in ev["payload"]["reason"]
    assert "bad.gcode" not in files(op)

    since = op.mark()
    assert slice_request(op, "tag.json", "bad2.gcode",
                         **{"profile.process.infill_pattern": "honeycomb"}).status_code == 202
    ev = op.wait_event(DONE, since=since, timeout=60, where=lambda p: p["gcode"] == "bad2.gcode")
    assert ev["type"] == "SlicingFailed"
    assert "--set: process.infill_pattern: must be 'rectilinear' or 'grid'" in ev["payload"]["reason"]


def test_an_unknown_profile_is_refused_not_replaced(octoprint):
    """OctoPrint slices with its default profile when the one named does not exist;
    qr3d refuses the request instead, before anything starts."""
    op = octoprint
    upload(op, "tag.json", json.dumps(tag_doc()))
    since = op.mark()
    r = slice_request(op, "tag.json", "typo.gcode", profile="zortrax-m200-abss")
    assert r.status_code == 400, r.text
    have = sorted(op.get("/api/slicing/qr3d/profiles").json())
    assert "zortrax-m200-abs" in have
    assert r.json()["error"] == (f"qr3d has no slicing profile 'zortrax-m200-abss' "
                                 f"(there are: {', '.join(have)})")
    time.sleep(1.0)
    assert not [m for m in op.messages_since(since) if "event" in m
                and m["event"]["type"].startswith("Slicing")]
    assert "typo.gcode" not in files(op)
    assert slice_request(op, "tag.json", "typo.gcode", profile="zortrax-m200-abs",
                         **{f"profile.{k}": v for k, v in TAG_OVERRIDES.items()}).status_code == 202
    assert op.wait_event(DONE, since=since, timeout=120)["type"] == "SlicingDone"


def test_the_require_setting_reaches_the_check(octoprint):
    """Settings > qr3d: "every decoder must read" goes into the slice's check (and the
    page that sets it is in OctoPrint's settings dialog)."""
    op = octoprint
    assert 'id="qr3d_require"' in op.get("/").text
    assert op.get("/api/settings").json()["plugins"]["qr3d"]["require"] == "any"
    r = op.post("/api/settings", json={"plugins": {"qr3d": {"require": "all"}}})
    assert r.status_code == 200, r.text
    try:
        upload(op, "tag.json", json.dumps(tag_doc()))
        since = op.mark()
        assert slice_request(op, "tag.json", "all.gcode",
                             **{f"profile.{k}": v for k, v in TAG_OVERRIDES.items()}).status_code == 202
        assert op.wait_event(DONE, since=since, timeout=120)["type"] == "SlicingDone"
        check = op.get("/api/plugin/qr3d").json()["last"]["result"]["check"]
        assert check["require"] == "all" and check["has_code"]
    finally:
        op.post("/api/settings", json={"plugins": {"qr3d": {"require": "any"}}})
