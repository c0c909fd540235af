"""The transport interface: bytes out and in, every call with a deadline.

A backend implements four small methods (``_write``, ``_read_some``, ``_drain``, ``_close``);
this class turns them into the exact contract the printer links rely on:

- :meth:`Transport.write` sends all of ``data`` or raises (a short count is :class:`ShortWrite`);
- :meth:`Transport.read` returns exactly ``n`` bytes or raises :class:`TransportTimeout` naming
  the device and what was awaited, never later than its deadline (plus one backend poll);
- :meth:`Transport.drain` discards whatever is pending without blocking.

Bytes a backend delivered beyond what was asked are kept (:attr:`Transport.buffered`) and
returned by the next read or drain, so a link can notice a reply that was longer than expected.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

from .errors import ShortWrite, TransportError, TransportTimeout, hexdump

__all__ = ["Transport", "deadline_ms"]


def deadline_ms(timeout_s: float) -> int:
    """A timeout in whole milliseconds, at least 1 (0 means "wait forever" to libusb)."""
    return max(1, int(round(float(timeout_s) * 1000.0)))


class Transport(ABC):
    """A byte pipe to one printer.

    Attributes
    ----------
    name : str
        Identifies the device in messages (its URI).
    readable : bool
        False for transports that never answer (files): links that need replies refuse them.
    """

    readable: bool = True

    def __init__(self, name: str):
        self.name = str(name)
        self._rx = bytearray()
        self._closed = False

    # ------------------------------------------------------------------ backend hooks
    @abstractmethod
    def _write(self, data: bytes, timeout_s: float) -> int:
        """Send ``data`` within ``timeout_s``; return the number of bytes accepted."""

    @abstractmethod
    def _read_some(self, max_n: int, timeout_s: float) -> bytes:
        """Return what arrives within ``timeout_s`` (at least 1 byte, or b"" on timeout).

        May return more than ``max_n`` bytes (a whole USB packet); the surplus is kept.
        """

    @abstractmethod
    def _drain(self) -> bytes:
        """Read whatever is pending without blocking."""

    @abstractmethod
    def _close(self) -> None:
        """Release the device."""

    # ------------------------------------------------------------------ public contract
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def buffered(self) -> int:
        """Bytes received beyond what reads asked for, not yet consumed."""
        return len(self._rx)

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError(self.name, "the transport is closed")

    def write(self, data: bytes, timeout_s: float) -> None:
        """Send all of ``data`` within ``timeout_s`` seconds.

        Raises
        ------
        ShortWrite
            The device accepted fewer bytes than ``len(data)``.
        TransportTimeout, Disconnected, TransportError
            From the backend.
        """
        self._check_open()
        data = bytes(data)
        if not data:
            return
        count = self._write(data, float(timeout_s))
        if count is None or int(count) != len(data):
            raise ShortWrite(self.name, 0 if count is None else int(count), len(data))

    def read(self, n: int, timeout_s: float) -> bytes:
        """Exactly ``n`` bytes, or :class:`TransportTimeout` once ``timeout_s`` has passed."""
        self._check_open()
        n = int(n)
        if n <= 0:
            return b""
        start = time.monotonic()
        deadline = start + float(timeout_s)
        buf = bytearray(self._rx)
        self._rx.clear()
        while len(buf) < n:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._rx[:0] = buf   # keep what arrived: a later drain discards it
                got = f"got {len(buf)}: {hexdump(buf)}" if buf else "got nothing"
                raise TransportTimeout(
                    self.name,
                    f"no reply within {timeout_s:.3g} s while awaiting {n} byte(s) ({got})",
                    errno=110)
            buf += self._read_some(n - len(buf), remaining)
        if len(buf) > n:
            self._rx += buf[n:]
        return bytes(buf[:n])

    def drain(self) -> bytes:
        """Read and return (for logging) whatever is pending, without blocking."""
        self._check_open()
        data = bytes(self._rx) + bytes(self._drain() or b"")
        self._rx.clear()
        return data

    def close(self) -> None:
        """Release the device (idempotent)."""
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.name} ({state})>"
