"""The OctoPrint plugin: qr3d as one of OctoPrint's slicers.

A thin layer: OctoPrint's slicing manager calls the SlicerPlugin methods;
the slice runs in a worker process (jobs.py, worker.py) through the qr3d
library; profiles map as profiles.py says; the panel (templates/, static/)
reads the last slice through the simple API and its picture through the
blueprint.
"""

from __future__ import annotations

import math
import os

import flask
import octoprint.plugin
import yaml
from octoprint.access.permissions import Permissions
from octoprint.events import Events
from octoprint.filemanager import ContentTypeMapping
from octoprint.slicing import SlicingCancelled, SlicingProfile

from ..atomic import atomic_write
from ..errors import QR3DError
from . import options as opts
from . import profiles
from .jobs import Cancelled, Failed, SliceJobs
from .records import Records

SLICER = "qr3d"
DEFAULT_PROFILE = "zortrax-m200-abs"     # the command line's default (commands/common.py)
REQUIRE = ("any", "all")                # `qr3d check --require`
MODEL_TYPES = {"qr3d": ContentTypeMapping(["json"], "application/json"),
               "step": ContentTypeMapping(["step", "stp"], "application/step")}


class Qr3dPlugin(octoprint.plugin.SlicerPlugin,
                 octoprint.plugin.StartupPlugin,
                 octoprint.plugin.SettingsPlugin,
                 octoprint.plugin.AssetPlugin,
                 octoprint.plugin.TemplatePlugin,
                 octoprint.plugin.SimpleApiPlugin,
                 octoprint.plugin.BlueprintPlugin,
                 octoprint.plugin.EventHandlerPlugin):

    def __init__(self):
        self._jobs = None
        self._records = None

    def initialize(self):
        self._jobs = SliceJobs(self._logger)
        self._records = Records(self.get_plugin_data_folder())

    # ------------------------------------------------------------ startup

    def on_after_startup(self):
        """qr3d's bundled profiles become OctoPrint slicing profiles (once:
        a profile the user changed is kept)."""
        have = self._slicing_manager.all_profiles(SLICER, require_configured=False)
        for name, data in profiles.bundled().items():
            if name not in have:
                self._slicing_manager.save_profile(SLICER, name, data, allow_overwrite=False,
                                                   display_name=name,
                                                   description=data["description"])

    # ------------------------------------------------------------ settings

    def get_settings_defaults(self):
        # require: which of the check's decoders must read the code ("any": at
        # least one, as a phone's scanner is one decoder; "all": every one)
        return {"require": "any"}

    def _require(self) -> str:
        v = self._settings.get(["require"])
        if v not in REQUIRE:
            raise Failed(f"qr3d plugin setting require must be 'any' or 'all', not {v!r}")
        return v

    # ------------------------------------------------------------ web interface

    def get_assets(self):
        return {"js": ["js/qr3d.js"], "css": ["css/qr3d.css"]}

    def is_template_autoescaped(self):
        return True

    def get_template_configs(self):
        return [{"type": "tab", "name": "qr3d", "template": "qr3d_tab.jinja2"},
                {"type": "settings", "name": "qr3d", "template": "qr3d_settings.jinja2",
                 "custom_bindings": False}]

    def is_api_protected(self):
        return True

    def get_api_commands(self):
        return {"cancel": []}

    def on_api_get(self, request):
        if not Permissions.SLICE.can():
            flask.abort(403)
        return flask.jsonify(last=self._records.last, verdicts=self._records.verdicts,
                             running=self._jobs.running())

    def on_api_command(self, command, data):
        if not Permissions.SLICE.can():
            flask.abort(403)
        if command == "cancel":
            model = data.get("model")
            stopped = [p for p, m in self._jobs.running_models().items()
                       if model is None or os.path.basename(m) == model]
            for path in stopped:
                self._jobs.cancel(path)
            return flask.jsonify(cancelled=len(stopped))
        return None

    def is_blueprint_protected(self):
        return True

    def is_blueprint_csrf_protected(self):
        return True

    @octoprint.plugin.BlueprintPlugin.route("/picture.png", methods=["GET"])
    def picture(self):
        if not Permissions.SLICE.can():
            flask.abort(403)
        path = self._records.picture_path()
        if not (self._records.last or {}).get("picture") or not path.exists():
            flask.abort(404, description="no picture: qr3d has not checked a sliced code yet")
        return flask.send_file(str(path), mimetype="image/png", max_age=0)

    def refuse_unknown_profile(self):
        """Before OctoPrint's API handles a request: a qr3d slice that names a
        slicing profile which does not exist is refused (400, naming it and the
        ones there are).  OctoPrint itself would slice with the default profile
        instead (slicing._temporary_profile): a print made with settings other
        than the ones asked for."""
        req = flask.request
        if req.method != "POST" or not req.path.startswith("/api/files/"):
            return None
        data = req.get_json(silent=True)
        if not isinstance(data, dict) or data.get("command") != "slice" or data.get("slicer") != SLICER:
            return None
        name = data.get("profile")
        if not name:
            return None                  # none named: the default, as OctoPrint documents
        have = self._slicing_manager.all_profiles(SLICER, require_configured=False)
        if name in have:
            return None
        return flask.make_response(flask.jsonify(
            error=f"qr3d has no slicing profile {name!r} (there are: {', '.join(sorted(have))})"), 400)

    # ------------------------------------------------------------ events

    def on_event(self, event, payload):
        if event == Events.SLICING_DONE and payload.get("slicer") == SLICER:
            disk = self._file_manager.path_on_disk(payload["stl_location"], payload["stl"])
            state = self._records.stored(disk, payload["gcode"])
            if state:
                self._push(state)
        elif event in (Events.FILE_REMOVED,) and payload.get("storage") == "local":
            self._records.forget(payload.get("path", ""))
        elif event == Events.PRINT_STARTED:
            v = self._records.verdicts.get(payload.get("path", ""))
            if v and v["has_code"] and not v["readable"]:
                self._logger.warning("printing %s: its QR code does NOT read (qr3d check)",
                                     payload.get("path"))

    def _push(self, state: dict) -> None:
        self._plugin_manager.send_plugin_message(self._identifier, {"last": state})

    # ------------------------------------------------------------ the slicer

    def is_slicer_configured(self):
        return True            # the slicer is the library itself: nothing to set up

    def get_slicer_properties(self):
        return {"type": SLICER, "name": "qr3d", "same_device": True, "progress_report": True,
                "source_file_types": list(MODEL_TYPES),
                "destination_extensions": ["gcode", "gco", "g"]}

    def get_slicer_extension_tree(self):
        return {"model": dict(MODEL_TYPES)}

    def get_slicer_default_profile(self):
        data = profiles.bundled()[DEFAULT_PROFILE]
        return SlicingProfile(SLICER, DEFAULT_PROFILE, data, display_name=DEFAULT_PROFILE,
                              description=data["description"])

    def get_slicer_profile(self, path):
        stored = self._read_profile(path)
        name = os.path.splitext(os.path.basename(path))[0]
        data = {k: stored[k] for k in profiles.LAYOUT_KEYS if k in stored}
        return SlicingProfile(SLICER, name, data,
                              display_name=stored.get("_display_name", name),
                              description=stored.get("_description", stored.get("description")))

    def save_slicer_profile(self, path, profile, allow_overwrite=True, overrides=None):
        if os.path.exists(path) and not allow_overwrite:
            raise OSError(f"the profile {path} exists and may not be overwritten")
        label = f"OctoPrint profile {profile.name!r}"
        try:
            data = profiles.normalize(profile.data, label=label)
            slicing, settings = opts.split(overrides)
            data["sets"] = data["sets"] + profiles.sets_from_overrides(settings, label=label)
            profiles.check(data, label=label)
            opts.check(slicing)
        except QR3DError as e:
            if flask.has_request_context():          # a PUT or PATCH of the profile
                flask.abort(400, description=str(e))
            # a slice's temporary profile: stored as given, and do_slice fails
            # with this message (an exception here would not reach the user)
            data = {"_invalid": str(e)}
            slicing = {}
        stored = dict(data, _display_name=profile.display_name or profile.name,
                      _description=profile.description or data.get("description", ""),
                      _profile=profile.name, _options=slicing)
        atomic_write(path, yaml.safe_dump(stored, sort_keys=False, allow_unicode=True))

    def _read_profile(self, path) -> dict:
        try:
            with open(path, encoding="utf-8") as f:
                doc = yaml.safe_load(f)
        except (OSError, yaml.YAMLError) as e:
            raise Failed(f"cannot read the slicing profile {path}: {e}") from None
        if not isinstance(doc, dict):
            raise Failed(f"the slicing profile {path} is not a qr3d profile")
        return doc

    def do_slice(self, model_path, printer_profile, machinecode_path=None, profile_path=None,
                 position=None, on_progress=None, on_progress_args=None, on_progress_kwargs=None):
        if machinecode_path is None:
            machinecode_path = os.path.splitext(model_path)[0] + ".gcode"
        if profile_path is None:
            stored = {**self.get_slicer_default_profile().data, "_profile": DEFAULT_PROFILE}
        else:
            try:
                stored = self._read_profile(profile_path)
            except Failed as e:
                return False, str(e)
        label = stored.get("_profile", "qr3d")
        state = self._records.started(os.path.basename(model_path), label)
        seq = state["seq"]
        self._push(state)
        picture = self._records.pending_picture(machinecode_path)

        def progress(fraction: float, message: str) -> None:
            if on_progress is not None:
                kwargs = dict(on_progress_kwargs or {})
                kwargs["_progress"] = fraction
                on_progress(*(on_progress_args or ()), **kwargs)
            now = self._records.progress(seq, fraction, message)
            if now:
                self._push(now)

        try:
            if "_invalid" in stored:
                raise Failed(stored["_invalid"])
            data = {k: stored[k] for k in profiles.LAYOUT_KEYS if k in stored}
            profile = profiles.check(data, label=f"OctoPrint profile {label!r}")
            _check_printer(printer_profile, profile)
            _check_position(position, profile)
            request = {"model": os.path.abspath(model_path), "profile": data,
                       "label": f"OctoPrint profile {label!r}", "options": stored.get("_options", {}),
                       "machinecode": machinecode_path, "picture": picture,
                       "require": self._require()}
            result = self._jobs.run(request, progress)
            _check_bounds(printer_profile, result["stats"]["bounds"])
        except Cancelled:
            self._push(self._records.finished(seq, "cancelled", picture=picture) or {})
            raise SlicingCancelled() from None
        except (Failed, QR3DError) as e:
            self._logger.info("qr3d could not slice %s: %s", model_path, e)
            self._push(self._records.finished(seq, "failed", error=str(e), picture=picture) or {})
            return False, str(e)
        self._push(self._records.finished(seq, "done", result=result, picture=picture,
                                          model_path=os.path.abspath(model_path)) or {})
        return True, {"analysis": analysis(result, profile)}

    def cancel_slicing(self, machinecode_path):
        self._jobs.cancel(machinecode_path)


# ---------------------------------------------------------------- checks

def _check_printer(printer_profile: dict | None, profile) -> None:
    """OctoPrint's printer profile must be the machine the qr3d profile is
    for, in what the G-code depends on."""
    if not printer_profile:
        return
    name = printer_profile.get("name") or printer_profile.get("id") or "?"
    volume = printer_profile.get("volume") or {}
    origin = volume.get("origin", "lowerleft")
    if origin != "lowerleft":
        raise Failed(f"OctoPrint's printer profile {name!r} has its origin at the bed's {origin}; "
                     "qr3d writes G-code for an origin at the lower left corner")
    nozzle = (printer_profile.get("extruder") or {}).get("nozzleDiameter")
    if nozzle is not None and not math.isclose(float(nozzle), profile.printer.nozzle_mm, abs_tol=1e-6):
        raise Failed(f"OctoPrint's printer profile {name!r} has a {float(nozzle):g} mm nozzle; "
                     f"the qr3d profile {profile.name!r} is for {profile.printer.nozzle_mm:g} mm")
    if printer_profile.get("heatedBed") is False and profile.material.bed_c > 0:
        raise Failed(f"OctoPrint's printer profile {name!r} has no heated bed; the qr3d profile "
                     f"{profile.name!r} heats the bed to {profile.material.bed_c} C "
                     "(set material.bed_c=0 or use another profile)")


def _check_position(position: dict | None, profile) -> None:
    """qr3d centres the part on the profile's bed; another position is refused,
    not ignored."""
    if not position:
        return
    cx, cy = profile.printer.bed_x_mm / 2, profile.printer.bed_y_mm / 2
    try:
        x, y = float(position["x"]), float(position["y"])
    except (KeyError, TypeError, ValueError):
        raise Failed(f"position must be {{x, y}} numbers, not {position!r}") from None
    if abs(x - cx) > 1e-6 or abs(y - cy) > 1e-6:
        raise Failed(f"qr3d places the part at the bed's centre ({cx:g}, {cy:g}); "
                     f"it cannot slice it at ({x:g}, {y:g})")


def _check_bounds(printer_profile: dict | None, bounds) -> None:
    volume = (printer_profile or {}).get("volume") or {}
    try:
        w, d, h = float(volume["width"]), float(volume["depth"]), float(volume["height"])
    except (KeyError, TypeError, ValueError):
        return
    x0, y0, z0, x1, y1, z1 = bounds
    if x0 < 0 or y0 < 0 or x1 > w or y1 > d or z1 > h:
        raise Failed(f"the sliced part spans ({x0:.1f}, {y0:.1f}, {z0:.1f})-({x1:.1f}, {y1:.1f}, "
                     f"{z1:.1f}) mm, outside the printer's {w:g} x {d:g} x {h:g} mm volume "
                     "(OctoPrint's printer profile)")


def analysis(result: dict, profile) -> dict:
    """OctoPrint's G-code analysis (filemanager.analysis.GcodeAnalysisQueue) from
    qr3d's own estimate."""
    s = result["stats"]
    x0, y0, z0, x1, y1, z1 = s["bounds"]
    radius = profile.printer.filament_mm / 2
    return {"estimatedPrintTime": s["time_s"],
            "filament": {"tool0": {"length": s["filament_mm"],
                                   "volume": math.pi * radius ** 2 * s["filament_mm"] / 1000.0}},
            "printingArea": {"minX": x0, "maxX": x1, "minY": y0, "maxY": y1,
                             "minZ": z0, "maxZ": z1},
            "dimensions": {"width": x1 - x0, "depth": y1 - y0, "height": z1 - z0}}
