"""Register the ``sim://`` URL handler with pyserial (idempotent).

pyserial imports ``<package>.protocol_<scheme>`` for every package listed in
``serial.protocol_handler_packages``.  Imported by ``printer/__init__.py``
and by host.py, so the handler is there even when ``printer`` is imported as
a namespace package (an editable install made before __init__.py existed).
"""
import serial


def register() -> None:
    if "printer" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("printer")


register()
