"""qr3d: embed a 3D QR code into B-spline surfaces, slice them directly, print.

Data flows one way: part -> surface -> embed -> solid -> slice -> toolpaths
-> G-code -> printer.  Each stage is a module (or sub-package) with one job.
"""

__version__ = "0.1.0"
