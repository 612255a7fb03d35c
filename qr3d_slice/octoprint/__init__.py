"""qr3d as an OctoPrint slicer plugin (``pip install "qr3d[octoprint]"``).

OctoPrint finds it through the ``octoprint.plugin`` entry point (named
``qr3d``, the plugin's identifier) and reads the ``__plugin_*__`` names
below.  Only OctoPrint imports this package: the command line never needs
OctoPrint, and nothing else in qr3d_slice imports it (tests/test_imports.py).
"""

__plugin_name__ = "qr3d"
def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("qr3d")
    except PackageNotFoundError:       # a source tree that is not installed
        return "unknown"


__plugin_version__ = _version()
__plugin_description__ = ("Slice parts that carry a 3D QR code grooved into their B-spline "
                          "surfaces, and check the code reads before printing")
__plugin_license__ = "MIT"
__plugin_pythoncompat__ = ">=3.11,<4"


def __plugin_load__():
    global __plugin_implementation__, __plugin_hooks__
    from .plugin import Qr3dPlugin
    __plugin_implementation__ = Qr3dPlugin()
    __plugin_hooks__ = {"octoprint.server.api.before_request":
                        lambda *args, **kwargs: [__plugin_implementation__.refuse_unknown_profile]}
