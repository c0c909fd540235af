"""Byte transports to printers, chosen by URI scheme; backends are imported only when used.

==========================================  ===================================================
``usb://VID:PID[/serial]``                  pyusb (hex ids: ``usb://044e:2002``)
``serial:`` + any pyserial URL              ``serial:/dev/ttyUSB0``, ``serial:socket://h:p``,
                                            ``serial:loop://``, ``serial:alpssim://`` (simulator)
``file://PATH``                             the job written atomically to PATH on close (PATH's
                                            folder must exist; PATH must not be a folder)
``sim://alps-MODEL[?fault=..&after=N..]``   the simulated ALPS printer
                                            (:mod:`drivers.alps.simulator`)
``sim://escp2[-NAME][?white_code=..]``      the simulated ESC/P2 flatbed
                                            (:mod:`drivers.escp2.simulator`)
==========================================  ===================================================

``sim://alps-*`` query keys: ``fault`` (comma-separated names from
:data:`drivers.alps.simulator.FAULTS`), ``after`` (data chunks handled normally before the
fault), ``delay_s`` (slow_ack), ``ink`` (ribbon_out), ``cassettes`` (comma-separated inks),
``out`` (folder for PNGs and the ledger), ``polls_per_pass``, ``decode`` / ``render`` (0/1;
pictures are made only with ``out`` or ``render=1``), ``render_dpi`` (a divisor of 600, 150 by
default, or ``full``). Every value is checked: a bad one is refused naming the parameter.
Example: ``sim://alps-md5500?fault=nak,slow_ack&after=2&delay_s=0.05&out=/tmp/prints``.

``sim://escp2`` query keys: ``white_code`` (the colour byte read as white, ``0x40`` or ``64``;
unverified), ``fault`` (``cable_pulled``, ``stall``, ``reject``: see
:data:`drivers.escp2.simulator.FAULTS`), ``after`` (host writes, or jobs for ``reject``, handled
normally first), ``out`` (PNGs and ``printed.jsonl``), ``render`` (0/1).
Example: ``sim://escp2?white_code=0x40&out=/tmp/prints``.

Pyusb and pyserial are optional (the ``hardware`` extra): a missing one raises
:class:`~drivers.transports.errors.MissingDependency` with the pip command, only when used.
"""

from __future__ import annotations

import importlib
from urllib.parse import parse_qs, urlsplit

from .base import Transport
from .errors import (DeviceBusy, DeviceNotFound, Disconnected, InvalidDevice, MissingDependency,
                     PermissionDenied, PrinterFault, ProtocolError, ShortWrite, TransportError,
                     TransportTimeout)

__all__ = [
    "open_transport", "check_device", "parse_usb_uri", "SCHEMES", "Transport", "TransportError",
    "InvalidDevice", "DeviceNotFound",
    "PermissionDenied", "DeviceBusy", "TransportTimeout", "Disconnected", "ShortWrite",
    "ProtocolError", "PrinterFault", "MissingDependency",
]

#: Scheme -> (module, usage).
SCHEMES: dict[str, tuple[str, str]] = {
    "usb": ("drivers.transports.usb", "usb://VID:PID[/serial]  (hex ids, e.g. usb://044e:2002)"),
    "serial": ("drivers.transports.serial",
               "serial:<pyserial url>  (serial:/dev/ttyUSB0, serial:socket://host:port, "
               "serial:loop://)"),
    "file": ("drivers.transports.file", "file://PATH  (the job is written atomically on close)"),
    "sim": ("drivers.transports.sim",
            "sim://MODEL[?fault=NAME&after=N&delay_s=S&ink=INK&out=DIR]  (simulated printer)"),
}


def _usage() -> str:
    return "; ".join(usage for _, usage in SCHEMES.values())


def parse_usb_uri(uri: str) -> tuple[int, int, str | None]:
    """``usb://044e:2002/SERIAL`` -> (0x044E, 0x2002, "SERIAL")."""
    rest = uri[len("usb://"):] if uri.lower().startswith("usb://") else uri
    ids, _, serial = rest.partition("/")
    vid_text, sep, pid_text = ids.partition(":")
    try:
        if not sep:
            raise ValueError
        vid, pid = int(vid_text, 16), int(pid_text, 16)
        if not (0 <= vid <= 0xFFFF and 0 <= pid <= 0xFFFF):
            raise ValueError
    except ValueError:
        raise ValueError(f"bad USB address {uri!r}: expected usb://VID:PID[/serial] with "
                         f"hexadecimal ids, e.g. usb://044e:2002") from None
    return vid, pid, (serial or None)


def _serial_url(uri: str) -> str:
    if uri.lower().startswith("serial+"):
        return uri[len("serial+"):]
    rest = uri[len("serial:"):]
    if rest.startswith("///"):        # serial:///dev/ttyUSB0
        rest = rest[2:]
    if not rest:
        raise ValueError(f"bad serial address {uri!r}: expected serial:<pyserial url>, "
                         f"e.g. serial:/dev/ttyUSB0 or serial:socket://host:port")
    return rest


def _scheme(text: str) -> str:
    """The URI's scheme (``serial`` for ``serial:``/``serial+``); ValueError if unknown."""
    lower = text.lower()
    if lower.startswith("serial:") or lower.startswith("serial+"):
        scheme = "serial"
    elif "://" in text:
        scheme = lower.split("://", 1)[0]
    else:
        scheme = ""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown transport {text!r}: supported schemes are {_usage()}")
    return scheme


def _file_path(text: str) -> str:
    path = text[len("file://"):]
    if not path:
        raise ValueError(f"bad file address {text!r}: expected file://PATH")
    return path


def _sim_parts(text: str) -> tuple[str, dict[str, str]]:
    parts = urlsplit(text)
    query = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
    return parts.netloc or parts.path.lstrip("/") or "alps-md5500", query


def check_device(uri: str) -> None:
    """Check a device URI as far as that is possible without opening the device.

    For a command to call before it plans or writes anything: the scheme is known, a USB address
    parses, a ``serial:`` URL is not empty, a ``file://`` path names a file in an existing folder
    (:func:`drivers.transports.file.check_file_target`), a ``sim://`` URI's model and query
    values are valid. Nothing is opened or written.

    Raises
    ------
    ValueError
        The URI is bad input (:class:`InvalidDevice` for a file:// path); the message names it.
    """
    text = str(uri)
    scheme = _scheme(text)
    if scheme == "usb":
        parse_usb_uri(text)
    elif scheme == "serial":
        _serial_url(text)
    elif scheme == "file":
        from .file import check_file_target

        check_file_target(_file_path(text), text)
    else:
        from .sim import SimTransport

        model, query = _sim_parts(text)
        SimTransport.from_query(model, query, name=text)


def open_transport(uri: str, *, timeout_s: float = 10.0, **options) -> Transport:
    """Open the transport a URI names.

    Parameters
    ----------
    uri : str
        See the module docstring for the schemes.
    timeout_s : float
        Deadline for opening (and the backend's default I/O deadline).
    **options
        Passed to the backend constructor (e.g. ``baudrate=`` for serial, ``backend=`` for a
        pyusb backend object, ``simulator=`` for an existing :class:`SimulatedAlps`).

    Raises
    ------
    ValueError
        Unknown scheme or malformed URI (the message lists the schemes); for ``file://``, a path
        that names a folder or lies in a folder that does not exist (:class:`InvalidDevice`).
    TransportError
        The backend could not open the device (see its subclasses).
    """
    text = str(uri)
    scheme = _scheme(text)
    module = importlib.import_module(SCHEMES[scheme][0])
    if scheme == "usb":
        vid, pid, serial = parse_usb_uri(text)
        return module.UsbTransport(vid, pid, serial, timeout_s=timeout_s, **options)
    if scheme == "serial":
        return module.SerialTransport(_serial_url(text), timeout_s=timeout_s, **options)
    if scheme == "file":
        return module.FileTransport(_file_path(text), **options)
    model, query = _sim_parts(text)
    return module.SimTransport.from_query(model, query, name=text, **options)
