"""``serial:<pyserial url>``: a serial port or any pyserial URL (pyserial imported lazily).

Opened with ``serial.serial_for_url(url, timeout=..., write_timeout=...)``; the write timeout is
always set, so a full buffer (``loop://`` holds only 4096 bytes) raises instead of blocking
forever. ``alpssim://`` (this package's simulator handler) is registered on first use.
"""

from __future__ import annotations

import errno as _errno
import queue
import time

from .base import Transport
from .errors import (DeviceBusy, Disconnected, MissingDependency, PermissionDenied,
                     TransportError, TransportTimeout, error_for_errno)

__all__ = ["SerialTransport", "register_url_handlers", "is_usable"]

HANDLER_PACKAGE = "drivers.transports"


def is_usable() -> bool:
    """True if pyserial can be imported."""
    try:
        import serial  # noqa: F401
    except ImportError:
        return False
    return True


def _import_serial(device: str):
    try:
        import serial
    except ImportError as exc:
        raise MissingDependency(device, "pyserial") from exc
    return serial


def register_url_handlers() -> None:
    """Make ``serial.serial_for_url("alpssim://...")`` find :mod:`.protocol_alpssim`."""
    serial = _import_serial("serial")
    if HANDLER_PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(HANDLER_PACKAGE)


class SerialTransport(Transport):
    """Transport over pyserial.

    Parameters
    ----------
    url : str
        A device path (``/dev/ttyUSB0``) or pyserial URL (``socket://host:port``, ``loop://``,
        ``alpssim://``).
    timeout_s : float
        Deadline for opening; reads and writes take their own.
    baudrate : int
        Line speed (ignored by most URL handlers; pyserial's ``loop://`` uses it to decide
        whether a write could finish within ``write_timeout``).
    **kwargs
        Passed to ``serial_for_url`` (``exclusive=True``, ``rtscts``...).
    """

    def __init__(self, url: str, *, timeout_s: float = 10.0, baudrate: int = 115200, **kwargs):
        super().__init__(f"serial:{url}")
        serial = _import_serial(self.name)
        register_url_handlers()
        self._serial_mod = serial
        try:
            self.port = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout_s,
                                              write_timeout=timeout_s, **kwargs)
        except serial.SerialException as exc:
            raise self._map(exc, "opening the port") from exc
        except ValueError as exc:
            raise TransportError(self.name, f"cannot open: {exc}") from exc

    def _map(self, exc: Exception, what: str) -> TransportError:
        serial = self._serial_mod
        if isinstance(exc, (serial.SerialTimeoutException, queue.Full)):
            return TransportTimeout(self.name, f"{what} did not complete in time "
                                    f"(the other end is not reading)", errno=_errno.ETIMEDOUT)
        err = getattr(exc, "errno", None)
        text = str(exc)
        if err == _errno.EACCES or "Permission denied" in text:
            return PermissionDenied.for_tty(self.name, what)
        if err == _errno.EBUSY or "busy" in text.lower():
            return DeviceBusy(self.name, f"port busy while {what}",
                              advice="another program holds the port: close it (check with "
                                     "`fuser -v` on the device)")
        if err in (_errno.ENODEV, _errno.EIO, _errno.ENXIO) or "disconnected" in text:
            return Disconnected(self.name, f"device disconnected while {what}: {text}",
                                errno=_errno.ENODEV)
        return error_for_errno(self.name, err, f"{what} failed: {text}")

    def _write(self, data: bytes, timeout_s: float) -> int:
        try:
            if self.port.write_timeout != timeout_s:
                self.port.write_timeout = timeout_s
            n = self.port.write(data)
            self.port.flush()
        except (self._serial_mod.SerialException, queue.Full, OSError) as exc:
            raise self._map(exc, f"writing {len(data)} bytes") from exc
        return len(data) if n is None else n

    def _read_some(self, max_n: int, timeout_s: float) -> bytes:
        try:
            if self.port.timeout != timeout_s:
                self.port.timeout = timeout_s
            return self.port.read(max_n)
        except (self._serial_mod.SerialException, OSError) as exc:
            raise self._map(exc, f"reading {max_n} bytes") from exc

    def _drain(self) -> bytes:
        out = bytearray()
        deadline = time.monotonic() + 0.05
        try:
            while time.monotonic() < deadline:
                n = self.port.in_waiting
                if not n:
                    break
                self.port.timeout = 0
                out += self.port.read(n)
        except (self._serial_mod.SerialException, OSError) as exc:
            raise self._map(exc, "draining input") from exc
        return bytes(out)

    def _close(self) -> None:
        try:
            self.port.close()
        except (self._serial_mod.SerialException, OSError):
            pass
