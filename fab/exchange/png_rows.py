"""A PNG written band of rows by band of rows, so a layer never has to be whole in memory.

8-bit RGBA, non-interlaced (PNG specification, ISO/IEC 15948): the rows are filtered with the
*Sub* filter (type 1: each byte less the same channel of the pixel to its left, which turns the
flat runs of a layer into zeros), deflated through one running zlib stream and written as IDAT
chunks as the stream gives them. Pillow (and every other PNG reader) decodes the result; the
tests read it back with Pillow.

Public objects: :class:`PngRowWriter`.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

__all__ = ["PngRowWriter"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Deflated bytes gathered before an IDAT chunk is written.
_CHUNK_BYTES = 1 << 20


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def sub_filtered(rows: np.ndarray) -> bytes:
    """Rows of RGBA pixels as PNG scanlines with the Sub filter.

    Parameters
    ----------
    rows : (n, W, 4) uint8

    Returns
    -------
    bytes
        ``n * (1 + 4 W)`` bytes: per row the filter byte 1, then each byte less the byte four
        before it (mod 256).
    """
    n, w, _ = rows.shape
    flat = rows.reshape(n, w * 4)
    out = np.empty((n, 1 + w * 4), np.uint8)
    out[:, 0] = 1
    out[:, 1:5] = flat[:, :4]
    np.subtract(flat[:, 4:], flat[:, :-4], out=out[:, 5:], dtype=np.uint8, casting="unsafe")
    return out.tobytes()


class PngRowWriter:
    """Write an RGBA PNG of known size from bands of rows, top to bottom.

    Parameters
    ----------
    path : path-like
        The file to write (created or truncated).
    width, height : int
        Pixels.
    level : int
        zlib level, 0-9.

    Raises
    ------
    ValueError
        From :meth:`write` when a band has the wrong width or would pass the last row, and
        from :meth:`close` when rows are missing.
    """

    def __init__(self, path: str | os.PathLike, width: int, height: int, level: int = 3):
        if width < 1 or height < 1:
            raise ValueError(f"PNG size must be positive, got {width} x {height}")
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        self.rows_written = 0
        self._zip = zlib.compressobj(level)
        self._pending: list[bytes] = []
        self._pending_bytes = 0
        self._fh = open(self.path, "wb")
        header = struct.pack(">IIBBBBB", self.width, self.height, 8, 6, 0, 0, 0)
        self._fh.write(_SIGNATURE + _chunk(b"IHDR", header))

    def write(self, rows: np.ndarray) -> None:
        """Append a band of rows, (n, width, 4) uint8."""
        rows = np.asarray(rows)
        if rows.dtype != np.uint8 or rows.ndim != 3 or rows.shape[1:] != (self.width, 4):
            raise ValueError(f"{self.path}: rows must be (n, {self.width}, 4) uint8, got {rows.shape} {rows.dtype}")
        if self.rows_written + rows.shape[0] > self.height:
            raise ValueError(f"{self.path}: {self.rows_written + rows.shape[0]} rows for a {self.height}-row image")
        self._add(self._zip.compress(sub_filtered(rows)))
        self.rows_written += rows.shape[0]

    def _add(self, data: bytes, flush: bool = False) -> None:
        if data:
            self._pending.append(data)
            self._pending_bytes += len(data)
        if self._pending_bytes >= _CHUNK_BYTES or (flush and self._pending_bytes):
            self._fh.write(_chunk(b"IDAT", b"".join(self._pending)))
            self._pending, self._pending_bytes = [], 0

    def close(self) -> None:
        """Finish the stream and the file (every row must have been written)."""
        if self._fh.closed:
            return
        try:
            if self.rows_written != self.height:
                raise ValueError(f"{self.path}: {self.rows_written} of {self.height} rows written")
            self._add(self._zip.flush(), flush=True)
            self._fh.write(_chunk(b"IEND", b""))
        finally:
            self._fh.close()

    def abandon(self) -> None:
        """Close the file unfinished (its folder is being thrown away)."""
        self._fh.close()

    def __enter__(self) -> "PngRowWriter":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()
