"""``file://PATH``: the job written to a file, atomically.

Bytes go to a hidden temporary file beside PATH; :meth:`FileTransport.close` flushes, fsyncs and
renames it to PATH (and fsyncs the folder), so PATH either does not exist or holds the complete
job. PATH's folder must exist (nothing is created: a mistyped folder is an error, not a new
tree), and PATH must not be a folder; either is :class:`~drivers.transports.errors.InvalidDevice`
(bad input), checked by :func:`check_file_target` before anything is written. Leaving the ``with`` block by an exception, or :meth:`FileTransport.abort`, discards the
temporary file. A file never answers: :attr:`readable` is False, ``drain`` returns nothing and
``read`` raises at once.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .base import Transport
from .errors import InvalidDevice, TransportError, TransportTimeout, error_for_errno

__all__ = ["FileTransport", "file_mode", "check_file_target"]


def file_mode() -> int:
    """Permissions an ordinary new file gets here (0o666 minus the umask; mkstemp uses 0o600)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def check_file_target(path: str | os.PathLike, name: str | None = None) -> Path:
    """``path`` as a place a job file can be written to, or :class:`InvalidDevice` saying why.

    The folder must exist and be a folder; the path itself must not be a folder. ``name`` is the
    device's name for the message (default ``file://PATH``).
    """
    path = Path(path)
    name = name or f"file://{path}"
    folder = path.parent
    if path.is_dir():
        raise InvalidDevice(name, f"{path} is a folder, not a file to write the job to",
                            advice=f"name a file in it, e.g. {path / 'job.rgl'}")
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise InvalidDevice(name, f"the folder {folder} {what}",
                            advice="create the folder first, or name a file in an existing one")
    return path


class FileTransport(Transport):
    """Collect writes in ``PATH.<random>.part`` and publish them as ``PATH`` on close."""

    readable = False

    def __init__(self, path: str | os.PathLike, **_ignored):
        self.path = Path(path)
        super().__init__(f"file://{self.path}")
        folder = check_file_target(self.path, self.name).parent
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".part", dir=folder)
        except OSError as exc:
            raise InvalidDevice(self.name, f"cannot create a file in {folder}: "
                                f"{exc.strerror}") from None
        self.temp_path = Path(tmp)
        self._fh = os.fdopen(fd, "wb")

    def _write(self, data: bytes, timeout_s: float) -> int:
        try:
            self._fh.write(data)
        except OSError as exc:
            raise error_for_errno(self.name, exc.errno, f"write failed: {exc.strerror}") from exc
        return len(data)

    def _read_some(self, max_n: int, timeout_s: float) -> bytes:   # pragma: no cover - see read
        return b""

    def read(self, n: int, timeout_s: float) -> bytes:
        self._check_open()
        if n <= 0:
            return b""
        raise TransportTimeout(self.name, f"a file never answers (awaited {n} byte(s))",
                               advice="a file:// device only takes the job bytes; to hear from "
                                      "the printer, give its own device (usb://, serial:)")

    def _drain(self) -> bytes:
        return b""

    def _close(self) -> None:
        try:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            os.chmod(self.temp_path, file_mode())
            os.replace(self.temp_path, self.path)
        except OSError as exc:
            self._discard()
            raise TransportError(self.name, f"could not publish the job: {exc}") from exc
        try:
            dir_fd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(dir_fd)
        except OSError:
            pass
        finally:
            os.close(dir_fd)

    def _discard(self) -> None:
        try:
            self._fh.close()
        except OSError:
            pass
        try:
            self.temp_path.unlink()
        except FileNotFoundError:
            pass

    def abort(self) -> None:
        """Discard everything written; PATH is left untouched."""
        if not self._closed:
            self._closed = True
            self._discard()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        else:
            self.close()
