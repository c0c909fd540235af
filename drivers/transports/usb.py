"""``usb://VID:PID[/serial]``: a USB printer through pyusb (imported lazily).

Open: find the device (listing what is connected when it is absent), pick the class-7
(printer) interface, detach the kernel driver if one is bound (libusb1; re-attached on close),
set the configuration if the device is unconfigured, claim the interface, find the bulk OUT and
IN endpoints, then send the IEEE 1284 GET_DEVICE_ID class request once (the MD-5500 answers
status only after it under libusb) and keep the parsed id in :attr:`UsbTransport.device_id`.

Every transfer has a deadline (pyusb takes milliseconds; never 0, which libusb reads as
"forever"). A short write count (libusb1 returns one instead of raising when a timeout hits
mid-transfer) raises :class:`~drivers.transports.errors.ShortWrite`. ``USBError`` errnos map to
the transport errors: 13 -> PermissionDenied (with the udev rule), 16 -> DeviceBusy
(usblp/CUPS), 110 -> TransportTimeout, 19 -> Disconnected, 32 -> ProtocolError (stall).
"""

from __future__ import annotations

import errno as _errno
import logging

from .base import Transport, deadline_ms
from .errors import (DeviceBusy, DeviceNotFound, Disconnected, MissingDependency, PermissionDenied,
                     ProtocolError, TransportError, TransportTimeout)

__all__ = ["UsbTransport", "parse_device_id", "is_usable", "PRINTER_CLASS", "GET_DEVICE_ID"]

log = logging.getLogger(__name__)

PRINTER_CLASS = 7
#: USB printer class request GET_DEVICE_ID: (bmRequestType, bRequest, max length).
GET_DEVICE_ID = (0xA1, 0, 1023)
# libusb1 error codes (usb.backend.libusb1) when a backend gives no errno
_LIBUSB_ERRNO = {-3: _errno.EACCES, -4: _errno.ENODEV, -6: _errno.EBUSY, -7: _errno.ETIMEDOUT,
                 -9: _errno.EPIPE, -1: _errno.EIO}


def is_usable() -> bool:
    """True if pyusb can be imported (a libusb library is still needed at open)."""
    try:
        import usb.core  # noqa: F401
    except ImportError:
        return False
    return True


def parse_device_id(raw: bytes) -> dict[str, str]:
    """IEEE 1284 device id (2-byte big-endian length, then ``KEY:value;...``) -> dict.

    Keys are upper-cased; the long forms MANUFACTURER / MODEL / COMMAND SET are also filed
    under MFG / MDL / CMD.
    """
    raw = bytes(raw)
    if len(raw) >= 2:
        n = int.from_bytes(raw[:2], "big")
        body = raw[2:n] if 2 <= n <= len(raw) else raw[2:]
    else:
        body = b""
    fields: dict[str, str] = {}
    for item in body.decode("latin-1").split(";"):
        key, sep, value = item.partition(":")
        if sep and key.strip():
            fields[key.strip().upper()] = value.strip()
    for long, short in (("MANUFACTURER", "MFG"), ("MODEL", "MDL"), ("COMMAND SET", "CMD")):
        if long in fields and short not in fields:
            fields[short] = fields[long]
    return fields


class UsbTransport(Transport):
    """Transport to a USB printer.

    Parameters
    ----------
    vid, pid : int
        Vendor and product id.
    serial : str or None
        Serial number, when several identical printers are connected.
    timeout_s : float
        Deadline for the control requests at open.
    backend : pyusb backend or None
        Passed to ``usb.core.find`` (tests pass a fake one).
    interface_class : int
        Interface class to claim (7 = printer).

    Attributes
    ----------
    device_id : dict
        Parsed IEEE 1284 device id ({} if the device did not answer).
    """

    def __init__(self, vid: int, pid: int, serial: str | None = None, *, timeout_s: float = 10.0,
                 backend=None, interface_class: int = PRINTER_CLASS):
        name = f"usb://{vid:04x}:{pid:04x}" + (f"/{serial}" if serial else "")
        super().__init__(name)
        self.vid, self.pid, self.serial = int(vid), int(pid), serial
        self.timeout_s = float(timeout_s)
        self.device_id: dict[str, str] = {}
        self.device_id_raw = b""
        self._reattach = False
        self._claimed = False
        self.ep_out = self.ep_in = None
        try:
            import usb.core
            import usb.util
        except ImportError as exc:
            raise MissingDependency(name, "pyusb") from exc
        self._core, self._util = usb.core, usb.util
        self.dev = self._find(backend)
        try:
            self._setup(interface_class)
        except BaseException:
            self._release()
            raise

    # ------------------------------------------------------------------ errors
    def _map(self, exc: Exception, what: str) -> TransportError:
        err = getattr(exc, "errno", None)
        if err is None:
            err = _LIBUSB_ERRNO.get(getattr(exc, "backend_error_code", None))
        if isinstance(exc, self._core.USBTimeoutError):
            err = _errno.ETIMEDOUT
        text = getattr(exc, "strerror", None) or str(exc)
        if err == _errno.EACCES:
            return PermissionDenied.for_usb(self.name, self.vid, self.pid, what)
        if err == _errno.EBUSY:
            return DeviceBusy(self.name, f"device busy while {what} (errno 16)")
        if err == _errno.ETIMEDOUT:
            return TransportTimeout(self.name, f"timed out while {what} (errno 110)", errno=err)
        if err == _errno.ENODEV:
            return Disconnected(self.name, f"device gone while {what} (errno 19)", errno=err)
        if err == _errno.EPIPE:
            return ProtocolError(self.name, f"the device stalled the endpoint while {what} "
                                 f"(errno 32)", advice="the printer refused the transfer; switch "
                                 "it off and on and send the job again")
        return TransportError(self.name, f"USB error while {what}: {text} (errno {err})", errno=err)

    # ------------------------------------------------------------------ open
    def _describe(self, dev) -> str:
        try:
            product = dev.product
        except Exception:                      # no permission to read strings, or no string
            product = None
        return f"{dev.idVendor:04x}:{dev.idProduct:04x}" + (f" {product}" if product else "")

    def _find(self, backend):
        core = self._core
        try:
            found = list(core.find(find_all=True, idVendor=self.vid, idProduct=self.pid,
                                   backend=backend))
        except core.NoBackendError as exc:
            raise MissingDependency(self.name, "libusb", message="pyusb found no libusb library",
                                    advice=(
                "pyusb found no libusb library: install libusb-1.0 (Debian/Ubuntu: "
                "`sudo apt install libusb-1.0-0`; Fedora: `sudo dnf install libusb1`; macOS: "
                "`brew install libusb`)")) from exc
        except core.USBError as exc:
            raise self._map(exc, "listing USB devices") from exc
        if self.serial is not None:
            def serial_of(d):
                try:
                    return d.serial_number
                except Exception:
                    return None
            found = [d for d in found if serial_of(d) == self.serial]
        if found:
            return found[0]
        try:
            connected = [self._describe(d) for d in core.find(find_all=True, backend=backend)]
        except core.USBError:
            connected = None
        what = "serial " + self.serial if self.serial else "device"
        raise DeviceNotFound(self.name, f"no USB {what} {self.vid:04x}:{self.pid:04x} found",
                             connected=connected)

    def _setup(self, interface_class: int) -> None:
        dev, util = self.dev, self._util
        USBError = self._core.USBError
        try:
            cfg = dev.get_active_configuration()
        except USBError as exc:
            if getattr(exc, "errno", None) in (_errno.EACCES, _errno.EBUSY, _errno.ENODEV):
                raise self._map(exc, "reading the configuration") from exc
            cfg = None                          # unconfigured
        if cfg is None:
            try:
                dev.set_configuration()
                cfg = dev.get_active_configuration()
            except USBError as exc:
                raise self._map(exc, "setting the configuration") from exc
        intf = util.find_descriptor(cfg, bInterfaceClass=interface_class)
        if intf is None:
            raise ProtocolError(self.name, f"the device has no class-{interface_class} (printer) "
                                f"interface", advice="check the VID:PID: this is not a printer")
        self.interface = intf.bInterfaceNumber
        self.alt_setting = intf.bAlternateSetting
        try:
            if dev.is_kernel_driver_active(self.interface):
                dev.detach_kernel_driver(self.interface)
                self._reattach = True
        except NotImplementedError:
            pass                                # not libusb1: nothing to detach
        except USBError as exc:
            raise self._map(exc, "detaching the kernel printer driver") from exc
        try:
            util.claim_interface(dev, self.interface)
            self._claimed = True
        except USBError as exc:
            raise self._map(exc, f"claiming interface {self.interface}") from exc

        def bulk(direction):
            return util.find_descriptor(intf, custom_match=lambda e: (
                util.endpoint_type(e.bmAttributes) == util.ENDPOINT_TYPE_BULK
                and util.endpoint_direction(e.bEndpointAddress) == direction))
        self.ep_out, self.ep_in = bulk(util.ENDPOINT_OUT), bulk(util.ENDPOINT_IN)
        if self.ep_out is None:
            raise ProtocolError(self.name, "the printer interface has no bulk OUT endpoint")
        self.readable = self.ep_in is not None
        self._read_device_id()

    def _read_device_id(self) -> None:
        req_type, request, length = GET_DEVICE_ID
        try:
            w_index = (self.interface << 8) | self.alt_setting
            raw = self.dev.ctrl_transfer(req_type, request, 0, w_index, length,
                                         timeout=deadline_ms(self.timeout_s))
        except self._core.USBError as exc:
            mapped = self._map(exc, "reading the IEEE 1284 device id")
            if isinstance(mapped, (Disconnected, PermissionDenied, DeviceBusy)):
                raise mapped from exc
            log.warning("%s: no IEEE 1284 device id (%s); status may not answer", self.name, exc)
            return
        self.device_id_raw = bytes(raw)
        self.device_id = parse_device_id(self.device_id_raw)

    # ------------------------------------------------------------------ I/O
    def _write(self, data: bytes, timeout_s: float) -> int:
        try:
            return self.ep_out.write(data, timeout=deadline_ms(timeout_s))
        except self._core.USBError as exc:
            raise self._map(exc, f"writing {len(data)} bytes") from exc

    def _read_size(self, max_n: int) -> int:
        packet = int(getattr(self.ep_in, "wMaxPacketSize", 64) or 64)
        return max(packet, -(-max_n // packet) * packet)   # whole packets: no overflow

    def _read_some(self, max_n: int, timeout_s: float) -> bytes:
        if self.ep_in is None:
            raise ProtocolError(self.name, "the printer interface has no bulk IN endpoint")
        try:
            return bytes(self.ep_in.read(self._read_size(max_n), timeout=deadline_ms(timeout_s)))
        except self._core.USBTimeoutError:
            return b""
        except self._core.USBError as exc:
            mapped = self._map(exc, f"reading {max_n} bytes")
            if isinstance(mapped, TransportTimeout):
                return b""
            raise mapped from exc

    def _drain(self) -> bytes:
        if self.ep_in is None:
            return b""
        out = bytearray()
        for _ in range(64):                      # bounded: a chatty device cannot stall open()
            chunk = self._read_some(1, 0.001)
            if not chunk:
                break
            out += chunk
        return bytes(out)

    def _release(self) -> None:
        dev = getattr(self, "dev", None)
        if dev is None:
            return
        USBError = self._core.USBError
        if self._claimed:
            try:
                self._util.release_interface(dev, self.interface)
            except USBError as exc:
                log.debug("%s: release_interface: %s", self.name, exc)
            self._claimed = False
        if self._reattach:
            try:
                dev.attach_kernel_driver(self.interface)
            except (USBError, NotImplementedError) as exc:
                log.warning("%s: could not re-attach the kernel printer driver: %s", self.name, exc)
            self._reattach = False
        try:
            self._util.dispose_resources(dev)
        except USBError as exc:
            log.debug("%s: dispose_resources: %s", self.name, exc)

    def _close(self) -> None:
        self._release()
