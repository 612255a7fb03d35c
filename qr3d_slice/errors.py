"""The one error type every stage raises for bad input.

A QR3DError says which file and which field is wrong, so the CLI can print
``qr3d: error: FILE: PATH: what is wrong`` and exit 2 without a traceback.
PATH is a JSON path such as ``surfaces.top.knots_u[7]`` (``$`` for the
document as a whole) or a profile key such as ``process.layer_height_mm``.
"""

from __future__ import annotations


class QR3DError(Exception):
    """Bad input, named by file and path.

    ``QR3DError(file, path, message)``; ``QR3DError(message)`` when neither
    is known (a deeper stage may fill them in later with ``located``).
    """

    def __init__(self, file: str | None, path: str | None = None,
                 message: str | None = None):
        if message is None and path is None:
            # one-argument form: QR3DError("message")
            file, message = None, file
        self.file = None if file is None else str(file)
        self.path = path
        self.message = "" if message is None else str(message)
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = [p for p in (self.file, self.path) if p]
        return ": ".join(parts + [self.message])

    def located(self, file: str | None = None, path: str | None = None) -> "QR3DError":
        """A copy with file / path filled in where they are still unknown."""
        return QR3DError(self.file or file, self.path or path, self.message)


def json_path(*parts: str | int) -> str:
    """``json_path("surfaces", "top", "knots_u", 7)`` -> ``surfaces.top.knots_u[7]``."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif out:
            out += "." + p
        else:
            out = p
    return out or "$"
