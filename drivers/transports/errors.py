"""Transport errors: each names the device and carries operator-facing advice.

Every error derives from :class:`TransportError` (``.device``, ``.message``, ``.advice``) and,
where one fits, from the matching built-in (``TransportTimeout`` is a ``TimeoutError``,
``PermissionDenied`` a ``PermissionError``...), so generic code can catch either.
``str(error)`` is ``"<device>: <message>"`` followed by the advice on its own line.

``InvalidDevice`` is also a ``ValueError``: the device address itself is bad input (a file:// path
naming a folder, or inside a folder that does not exist), so commands exit 2, not 1.

Public objects: :class:`TransportError`, :class:`InvalidDevice`, :class:`DeviceNotFound`,
:class:`PermissionDenied`,
:class:`DeviceBusy`, :class:`TransportTimeout`, :class:`Disconnected`, :class:`ShortWrite`,
:class:`ProtocolError`, :class:`PrinterFault`, :class:`MissingDependency`, :func:`udev_rule`,
:func:`hexdump`, :data:`UDEV_RULES_FILE`.
"""

from __future__ import annotations

import errno as _errno
from collections.abc import Iterable

__all__ = [
    "TransportError", "InvalidDevice", "DeviceNotFound", "PermissionDenied", "DeviceBusy", "TransportTimeout",
    "Disconnected", "ShortWrite", "ProtocolError", "PrinterFault", "MissingDependency",
    "udev_rule", "hexdump", "UDEV_RULES_FILE", "UDEV_RELOAD", "error_for_errno",
]

UDEV_RULES_FILE = "/etc/udev/rules.d/60-multilayer.rules"
UDEV_RELOAD = "sudo udevadm control --reload-rules && sudo udevadm trigger"


def hexdump(data: bytes, limit: int = 64) -> str:
    """``"02 80 21 ... (+n more)"``: the first ``limit`` bytes of ``data`` in hex."""
    data = bytes(data)
    text = data[:limit].hex(" ") if data else "(nothing)"
    if len(data) > limit:
        text += f" ... (+{len(data) - limit} more bytes)"
    return text


def udev_rule(vid: int, pid: int) -> str:
    """The udev rule line that gives the logged-in user access to one USB device."""
    return (f'SUBSYSTEM=="usb", ATTR{{idVendor}}=="{vid:04x}", ATTR{{idProduct}}=="{pid:04x}", '
            f'MODE="0660", TAG+="uaccess"')


class TransportError(Exception):
    """Base of all transport errors.

    Attributes
    ----------
    device : str
        The transport's name (``usb://044e:2002``, ``serial:/dev/ttyUSB0``...).
    message : str
        What went wrong.
    advice : str
        What the operator should do about it (may be empty).
    errno : int or None
        The OS errno behind the error, when there was one.
    """

    default_advice = ""

    def __init__(self, device: str, message: str, *, advice: str | None = None,
                 errno: int | None = None):
        self.device = str(device)
        self.message = str(message)
        self.advice = self.default_advice if advice is None else str(advice)
        super().__init__(self._text())
        self.errno = errno

    def _text(self) -> str:
        text = f"{self.device}: {self.message}"
        if self.advice:
            text += f"\n  what to do: {self.advice}"
        return text

    def __str__(self) -> str:
        return self._text()


class InvalidDevice(TransportError, ValueError):
    """The device address cannot name a printer or a job file: bad input, not a printer fault."""


class DeviceNotFound(TransportError, FileNotFoundError):
    """No device matches; ``.connected`` lists what is connected (one description each, or None
    when the backend cannot enumerate)."""

    def __init__(self, device: str, message: str, *, connected: Iterable[str] | None = None,
                 advice: str | None = None, errno: int | None = None):
        self.connected = None if connected is None else list(connected)
        if self.connected:
            message += "; connected devices: " + ", ".join(self.connected)
        elif self.connected is not None:
            message += "; no devices are connected"
        if advice is None:
            advice = ("check the cable and that the printer is switched on; "
                      "use the VID:PID of one of the connected devices listed above")
        super().__init__(device, message, advice=advice, errno=errno)


class PermissionDenied(TransportError, PermissionError):
    """Errno 13: the user may not open the device."""

    @classmethod
    def for_usb(cls, device: str, vid: int, pid: int, what: str) -> "PermissionDenied":
        advice = (f"add the line\n    {udev_rule(vid, pid)}\n  to {UDEV_RULES_FILE}, "
                  f"run `{UDEV_RELOAD}`, then unplug and replug the printer "
                  f"(or run once as root to confirm it is a permission problem)")
        return cls(device, f"permission denied while {what} (errno 13)", advice=advice,
                   errno=_errno.EACCES)

    @classmethod
    def for_tty(cls, device: str, what: str) -> "PermissionDenied":
        advice = ("add your user to the group owning the port (usually `sudo usermod -aG "
                  "dialout $USER`, then log out and in again)")
        return cls(device, f"permission denied while {what} (errno 13)", advice=advice,
                   errno=_errno.EACCES)


class DeviceBusy(TransportError):
    """Errno 16: another driver or program holds the device."""

    default_advice = (
        "the kernel printer driver usblp or CUPS holds the device: release it with "
        "`sudo rmmod usblp` (blacklist it in /etc/modprobe.d to make that permanent), "
        "or stop CUPS (`sudo systemctl stop cups`) or remove its queue for this printer "
        "(`lpadmin -x QUEUE`); also close any other program talking to the printer")

    def __init__(self, device: str, message: str, *, advice: str | None = None,
                 errno: int | None = _errno.EBUSY):
        super().__init__(device, message, advice=advice, errno=errno)


class TransportTimeout(TransportError, TimeoutError):
    """Errno 110 or a read/write deadline passed."""

    default_advice = ("check that the printer is switched on and connected; "
                      "if it stays silent, switch it off and on")


class Disconnected(TransportError, ConnectionError):
    """ENODEV (errno 19): the device went away (cable pulled, printer switched off)."""

    default_advice = ("reconnect the cable and check the printer's power, then send the job "
                      "again (an ALPS sheet cannot resume mid-sheet: it restarts)")


class ShortWrite(TransportError):
    """Fewer bytes were accepted than were written."""

    default_advice = ("the printer accepted only part of the data: it may be stalled or "
                      "out of memory; switch it off and on, then send the job again")

    def __init__(self, device: str, sent: int, expected: int, *, advice: str | None = None):
        self.sent, self.expected = int(sent), int(expected)
        super().__init__(device, f"short write: {sent} of {expected} bytes accepted",
                         advice=advice)


class ProtocolError(TransportError):
    """A bad or unexpected reply (``.data`` holds it)."""

    default_advice = ("the printer's reply makes no sense here: check that the printer "
                      "profile's [device] link matches the printer (link = \"packet\" for an "
                      "MD-5500 on direct USB, link = \"raw\" for an MD-5000 behind a "
                      "USB-parallel cable) and that no other program talks to it; then switch "
                      "it off and on")

    def __init__(self, device: str, message: str, *, data: bytes = b"",
                 advice: str | None = None):
        self.data = bytes(data)
        if data:
            message += f" [received: {hexdump(self.data)}]"
        super().__init__(device, message, advice=advice)


class PrinterFault(TransportError):
    """The printer reported a fault state in its status (``.status``: the parsed status)."""

    def __init__(self, device: str, message: str, *, status=None, advice: str | None = None):
        self.status = status
        super().__init__(device, message, advice=advice)


class MissingDependency(TransportError, ImportError):
    """An optional package (pyusb, pyserial) is not installed."""

    def __init__(self, device: str, package: str, *, advice: str | None = None,
                 message: str | None = None):
        self.package = package
        if advice is None:
            advice = (f"install it into this environment: `pip install {package}` "
                      f"(or `pip install 'multilayer[hardware]'` for pyusb and pyserial)")
        if message is None:
            message = f"the Python package {package!r} is not installed"
        super().__init__(device, message, advice=advice)


def error_for_errno(device: str, err: int | None, message: str) -> TransportError:
    """The generic error class for an OS errno (no device-specific advice)."""
    if err == _errno.EACCES:
        return PermissionDenied(device, message, errno=err)
    if err == _errno.EBUSY:
        return DeviceBusy(device, message, errno=err)
    if err in (_errno.ETIMEDOUT, getattr(_errno, "EAGAIN", None)):
        return TransportTimeout(device, message, errno=err)
    if err == _errno.ENOENT:
        return DeviceNotFound(device, message, errno=err,
                              advice="check the device path and that the device is plugged in")
    if err in (_errno.ENODEV, _errno.ENXIO, _errno.EIO, _errno.EPIPE):
        return Disconnected(device, message, errno=err)
    return TransportError(device, message, errno=err)
