/*
 * The qr3d panel: the last slice, the picture of its code and the check's
 * verdict; and before a print starts, a warning when the G-code's code does
 * not read.  State comes from GET /api/plugin/qr3d and the plugin's pushes.
 */
$(function () {
    function Qr3dViewModel(parameters) {
        var self = this;
        self.loginState = parameters[0];

        self.last = ko.observable(null);
        self.verdicts = {};

        self.done = ko.pureComputed(function () {
            var l = self.last();
            return !!l && l.state === "done" && !!l.result;
        });
        self.check = ko.pureComputed(function () {
            return self.done() ? self.last().result.check : null;
        });
        self.readable = ko.pureComputed(function () {
            var c = self.check();
            return c && c.has_code ? c.readable : null;
        });
        self.verdict = ko.pureComputed(function () {
            var c = self.check();
            if (!c) return "";
            if (!c.has_code) return gettext("This part carries no code.");
            var by = c.require === "all" ? gettext("qr3d check, every decoder") : gettext("qr3d check");
            return c.readable
                ? gettext("The code reads") + " (" + by + ")."
                : gettext("The code does NOT read") + " (" + by + "): " +
                  gettext("do not print this part as it is.");
        });
        self.detectors = ko.pureComputed(function () {
            var c = self.check();
            return c ? c.detectors : [];
        });
        self.summary = ko.pureComputed(function () {
            if (!self.done()) return "";
            var s = self.last().result.stats;
            return s.layer_count + " layers, ~" + Math.round(s.time_s / 60) + " min, " +
                s.filament_g.toFixed(1) + " g filament" +
                (self.last().gcode ? " \u2192 " + self.last().gcode : "");
        });
        self.pictureUrl = ko.pureComputed(function () {
            var l = self.last();
            if (!l || !l.picture || l.state !== "done") return null;
            return BASEURL + "plugin/qr3d/picture.png?seq=" + l.seq;
        });

        self.update = function (data) {
            if (data.verdicts) self.verdicts = data.verdicts;
            if (data.last !== undefined) self.last(data.last && data.last.seq ? data.last : null);
            var l = self.last();
            if (l && l.gcode && l.state === "done" && l.result) {
                self.verdicts[l.gcode] = {
                    has_code: l.result.check.has_code,
                    readable: l.result.check.readable
                };
            }
        };

        self.refresh = function () {
            if (!self.loginState.isUser()) return;
            OctoPrint.simpleApiGet("qr3d").done(self.update);
        };

        self.cancel = function () {
            var l = self.last();
            OctoPrint.simpleApiCommand("qr3d", "cancel", l ? {model: l.model} : {});
        };

        self.onStartupComplete = self.refresh;
        self.onUserLoggedIn = self.refresh;

        self.onDataUpdaterPluginMessage = function (plugin, data) {
            if (plugin !== "qr3d") return;
            self.update(data);
        };

        // A part whose code does not read is flagged before it prints.
        self.onBeforePrintStart = function (start, data) {
            var v = data && data.origin === "local" ? self.verdicts[data.path] : null;
            if (!v || !v.has_code || v.readable) return true;
            showConfirmationDialog({
                title: gettext("The QR code does not read"),
                message: _.sprintf(
                    gettext("qr3d check could not read the code of %(name)s from its G-code's roads."),
                    {name: _.escape(data.path)}
                ),
                question: gettext("Print it anyway?"),
                proceed: gettext("Print anyway"),
                onproceed: start
            });
            return false;
        };
    }

    OCTOPRINT_VIEWMODELS.push({
        construct: Qr3dViewModel,
        dependencies: ["loginStateViewModel"],
        elements: ["#tab_plugin_qr3d"]
    });
});
