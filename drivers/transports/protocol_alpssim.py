"""pyserial URL handler ``alpssim://[MODEL][?query]``: a serial port whose far end is a
:class:`~drivers.alps.simulator.SimulatedAlps` (same query keys as ``sim://``).

Registered by :func:`drivers.transports.serial.register_url_handlers` (it appends
``"drivers.transports"`` to ``serial.protocol_handler_packages``), after which
``serial.serial_for_url("alpssim://")`` returns :class:`Serial`; ``.simulator`` is the printer.
Shape follows pyserial's ``serial/urlhandler/protocol_loop.py``. Importing this module needs
pyserial.
"""

from __future__ import annotations

import errno
import time
from urllib.parse import parse_qs, urlsplit

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

__all__ = ["Serial"]


class Serial(SerialBase):
    """Serial-port lookalike backed by a simulated ALPS printer."""

    def __init__(self, *args, simulator=None, **kwargs):
        self.simulator = simulator
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.simulator is None:
            self.simulator = self.from_url(self.port)
        self.is_open = True

    def from_url(self, url: str):
        from drivers.alps.simulator import SimulatedAlps

        parts = urlsplit(url)
        if parts.scheme != "alpssim":
            raise SerialException(f"expected alpssim://[MODEL][?fault=...], got {url!r}")
        query = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
        try:
            return SimulatedAlps.from_query(parts.netloc or "alps-md5500", query)
        except ValueError as exc:
            raise SerialException(f"alpssim: {exc}") from exc

    def close(self) -> None:
        self.is_open = False
        super().close()

    def _reconfigure_port(self) -> None:
        pass

    def _check(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        if not self.simulator.connected:
            raise SerialException(errno.ENODEV, "device disconnected")

    @property
    def in_waiting(self) -> int:
        self._check()
        return self.simulator.ready_bytes()

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes; waits up to ``timeout`` (None: 60 s at most, never forever)."""
        self._check()
        timeout = 60.0 if self._timeout is None else float(self._timeout)
        deadline = time.monotonic() + timeout
        data = bytearray()
        while len(data) < size:
            remaining = deadline - time.monotonic()
            if remaining <= 0 and data:
                break
            try:
                if timeout == 0:
                    got = self.simulator.host_drain()[: size - len(data)]
                else:
                    got = self.simulator.host_read(size - len(data), max(0.0, remaining))
            except ConnectionError:
                raise SerialException(errno.ENODEV, "device disconnected") from None
            if not got:
                break
            data += got
        return bytes(data)

    def write(self, data) -> int:
        self._check()
        data = to_bytes(data)
        try:
            n = self.simulator.host_write(data)
        except ConnectionError:
            raise SerialException(errno.ENODEV, "device disconnected") from None
        if not self.simulator.connected:
            raise SerialException(errno.ENODEV, f"device disconnected after {n} bytes")
        return n

    def reset_input_buffer(self) -> None:
        self._check()
        self.simulator.host_drain()

    def reset_output_buffer(self) -> None:
        self._check()

    def cancel_read(self) -> None:
        pass

    def cancel_write(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
