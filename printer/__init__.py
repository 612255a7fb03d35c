"""qr3d printer host: stream G-code to Marlin over pyserial.

Importing this package registers the ``sim://`` URL handler with pyserial,
so a simulated Marlin printer opens through ``serial.serial_for_url`` exactly
like a real port.
"""
from . import registration  # noqa: F401  (side effect: sim:// handler)
